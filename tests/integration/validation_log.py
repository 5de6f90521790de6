"""Measured numbers of the validation tests, for the GPU script (tools/gpu/gpu_validation.sh).

``record(name, data)`` adds ``data`` under ``name`` to the JSON file named by the environment
variable ``WARPDEM_VALIDATION_OUT`` (nothing when it is unset), and the same as a Markdown
section to the file with the suffix ``.md``. Each test writes its numbers before asserting, so a
failing test still leaves what it measured."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

ENV = "WARPDEM_VALIDATION_OUT"


def record(name: str, data: dict[str, Any]) -> Path | None:
    """Store ``data`` (JSON-serialisable) under ``name``; returns the JSON path or None."""
    target = os.environ.get(ENV)
    if not target:
        return None
    path = Path(target)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = json.loads(path.read_text()) if path.is_file() else {}
    doc[name] = data
    path.write_text(json.dumps(doc, indent=1, default=str))
    md = path.with_suffix(".md")
    lines = [f"## {n}\n\n```json\n{json.dumps(v, indent=1, default=str)}\n```\n" for n, v in doc.items()]
    md.write_text("# warpdem validation numbers\n\n" + "\n".join(lines))
    return path


def run_point(cfg_path: str, overrides: list[str], out: Path, device: str):
    """One ``warpdem.run.run`` of a scene with overrides into ``out`` on ``device``."""
    from warpdem.config import load_config
    from warpdem.run import run

    cfg = load_config(cfg_path, [*overrides, f'output.dir="{out}"', "output.quiet=true"])
    return run(cfg, device=device, quiet=True)


def gpu_first(device: str) -> None:
    """Skip the CPU variant of a validation test where a GPU is present (it runs on cuda:0)."""
    import pytest
    import warp as wp

    if device == "cpu" and wp.is_cuda_available():
        pytest.skip("validation runs on cuda:0 where a GPU is present")
