"""The run loop's frame keeper (``warpdem.run._FrameKeeper``): the discharge samples it keeps for
``forcechains.png`` are read with the full contacts, the others with the fields their measurements
need only (issue 8, session 15), so ``due()`` must say exactly which ``add()`` keeps."""

from __future__ import annotations

from warpdem.measure.arch import ARCH_FIELDS
from warpdem.run import _KEPT_FIELDS, _SAMPLE_FIELDS, _FrameKeeper


def test_due_says_which_frames_add_keeps():
    keeper = _FrameKeeper(cap=3)
    announced = []
    for k in range(100):
        due = keeper.due()
        keeper.add(k)
        if due:
            announced.append(k)
            assert keeper.frames[-1] == k  # kept: the newest (thinning keeps every other from the first)
        else:
            assert k not in keeper.frames
    # at most 2 x cap frames, evenly spread from the first, every one of them announced by due()
    assert 3 < len(keeper.frames) <= 6
    assert set(keeper.frames) <= set(announced)
    assert keeper.frames == sorted(keeper.frames) and keeper.frames[0] == 0
    assert len({b - a for a, b in zip(keeper.frames[:-1], keeper.frames[1:], strict=True)}) == 1


def test_sample_fields_cover_the_measurements():
    """A sample's fields hold what the arch search and the velocity profile read; a kept frame
    adds what the force-chain picture reads (contact points, normals, tangential forces)."""
    assert ARCH_FIELDS <= _SAMPLE_FIELDS and {"velocity"} <= _SAMPLE_FIELDS
    assert {"point", "normal", "ft"} == set(_KEPT_FIELDS) and not (_KEPT_FIELDS & _SAMPLE_FIELDS)
