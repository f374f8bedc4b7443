"""Which ranked hairstyles the fitted method blends into one result."""

from __future__ import annotations

from struct2hair.fitted import _blendable
from struct2hair.retrieval import Candidate


def _candidate(index, family, **params):
    return Candidate(index, family, 500_000 + index, params, 0.1, 0.1, 10.0, 2)


def test_winners_are_blended_within_one_texture_only():
    bob, side = _candidate(0, "bob", wave_amplitude=0.0), _candidate(1, "side_part")
    curly = _candidate(2, "curly", curl_radius=0.01)
    afro = _candidate(3, "afro", curl_radius=0.004)
    bun = _candidate(4, "bun", ponytail=1.0, bun=1.0, tie_height=0.0)
    assert _blendable(bob, side) and _blendable(curly, afro) and _blendable(bob, bun)
    assert not _blendable(bob, curly) and not _blendable(curly, bob)
    assert not _blendable(afro, bun)
