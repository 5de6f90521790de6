"""tools/gpu/stage_warp_xz.sh and install_warp_xz.sh: a wheel staged in three parts (as ../shared/gpu/stage-warp.sh
leaves it) comes back as two tar.xz parts, and the device's side joins them, checks them and imports the package.
A stand-in wheel (a few files, a fake ``warp``) in a scratch git repository plays the real one (149 MB)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(not (shutil.which("xz") and shutil.which("sha256sum") and shutil.which("git")),
                                reason="needs xz, sha256sum and git")

FAKE_WARP = "__version__ = '0.0+test'\n\ndef init():\n    pass\n\ndef get_cuda_device_count():\n    return 0\n"


def _staged_repo(tmp_path: Path) -> Path:
    repo = tmp_path / "repo"
    (repo / "tools" / "gpu").mkdir(parents=True)
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    for s in ("stage_warp_xz.sh", "install_warp_xz.sh"):
        shutil.copy(ROOT / "tools" / "gpu" / s, repo / "tools" / "gpu" / s)
    name = "warp_lang-0.0-py3-none-any.whl"
    whl = tmp_path / name
    with zipfile.ZipFile(whl, "w") as z:
        z.writestr("warp/__init__.py", FAKE_WARP)
        z.writestr("warp/bin/warp.so", os.urandom(30000))  # (incompressible: the parts' sizes mean something)
        z.writestr("warp/examples/assets/big.usd", b"x" * 1000)  # (left out by the staging)
        z.writestr("warp_lang-0.0.dist-info/METADATA", "Name: warp-lang\nVersion: 0.0\n")
    data = whl.read_bytes()
    third = len(data) // 3 + 1
    for k, d in enumerate((".wc1", ".wc2", ".wc3")):
        (repo / d).mkdir()
        (repo / d / f"part.{k:02d}").write_bytes(data[k * third:(k + 1) * third])
    (repo / ".wc3" / "WHEEL_NAME").write_text(name + "\n")
    (repo / ".wc3" / "SHA256").write_text(hashlib.sha256(data).hexdigest() + "\n")
    return repo


def test_three_parts_become_two_and_install_on_the_device_side(tmp_path):
    repo = _staged_repo(tmp_path)
    out = subprocess.run(["bash", "tools/gpu/stage_warp_xz.sh"], cwd=repo, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    p1, p2 = repo / ".wx1" / "part.00", repo / ".wx2" / "part.01"
    assert abs(p1.stat().st_size - p2.stat().st_size) <= 1  # two halves
    assert p1.stat().st_size + p2.stat().st_size > 30000  # (the random 30 kB does not compress)
    assert "/.wx1/" in (repo / ".git" / "info" / "exclude").read_text().split()  # ignored: never committed
    wx, site = tmp_path / "wx", tmp_path / "site"
    wx.mkdir()
    shutil.copy(p1, wx / "part.00")  # call 1
    env = dict(os.environ, WX_DIR=str(wx), SITE_DIR=str(site), PATH=os.environ["PATH"])
    env.pop("PYTHONPATH", None)
    run = subprocess.run(["bash", ".wx2/install_warp_xz.sh"], cwd=repo, capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stderr
    assert "warp 0.0+test 0 CUDA device(s)" in run.stdout
    assert (site / "warp_lang-0.0.dist-info" / "METADATA").is_file()
    assert not (site / "warp" / "examples" / "assets").exists()
    got = subprocess.run([sys.executable, "-c", "import warp; print(warp.__file__)"], capture_output=True,
                         text=True, env=dict(env, PYTHONPATH=str(site)))
    assert Path(got.stdout.strip()).resolve() == (site / "warp" / "__init__.py").resolve()


def test_a_damaged_part_stops_the_install(tmp_path):
    repo = _staged_repo(tmp_path)
    assert subprocess.run(["bash", "tools/gpu/stage_warp_xz.sh"], cwd=repo, capture_output=True).returncode == 0
    wx, site = tmp_path / "wx", tmp_path / "site"
    wx.mkdir()
    bad = bytearray((repo / ".wx1" / "part.00").read_bytes())
    bad[len(bad) // 2] ^= 0xFF
    (wx / "part.00").write_bytes(bytes(bad))
    env = dict(os.environ, WX_DIR=str(wx), SITE_DIR=str(site))
    run = subprocess.run(["bash", ".wx2/install_warp_xz.sh"], cwd=repo, capture_output=True, text=True, env=env)
    assert run.returncode != 0
    assert "FAILED" in run.stdout + run.stderr  # (sha256sum -c names the failed check)
    assert not (site / "warp").exists()  # nothing unpacked
