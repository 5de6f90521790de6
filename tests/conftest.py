"""Shared fixtures.

``device``: every test that asks for it runs once per Warp device present
(``cpu`` always, ``cuda:0`` where a GPU exists), so the same command runs the
GPU tests on the GPU machine. Warp is imported only when a test needs it.
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("WARP_CACHE_PATH", os.path.expanduser("~/.cache/warpdem-warp"))


def _warp_devices() -> list[str]:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    devices = ["cpu"]
    if wp.is_cuda_available():
        devices.append("cuda:0")
    return devices


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "device" in metafunc.fixturenames:
        metafunc.parametrize("device", _warp_devices())
