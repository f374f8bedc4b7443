"""Which ranked hairstyles the fitted method blends into one result."""

from __future__ import annotations

import math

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


def test_fit_hairstyle_grows_guides_from_the_best_texture_only(diffusion_head, monkeypatch):
    """A curly winner and a straight near-tie: the straight one is left out of the
    guides (its strands would hang as a wall below the curls); two straight near-ties
    are both used (their lengths are let through here: the length gate has its own
    test)."""
    import numpy as np

    import struct2hair.fitted as fitted
    import struct2hair.retrieval as retrieval
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.fitted import fit_hairstyle
    from struct2hair.render import render_ground_truth

    library = retrieval.build_retrieval_library(diffusion_head, count=3, n_strands=100,
                                                n_points=16, families=("bob", "curly",
                                                                      "side_part"),
                                                progress=False)
    entries = {e["family"]: (i, e) for i, e in enumerate(library.entries)}

    def ranked(*families):
        return [Candidate(entries[f][0], f, entries[f][1]["seed"], entries[f][1]["params"],
                          0.1 + 0.005 * k, 0.1, 10.0, 2) for k, f in enumerate(families)]

    monkeypatch.setattr(fitted, "BLEND_LENGTH_RATIO", 100.0)
    camera = eval_camera(192)
    region = hair_region_mask(render_ground_truth(library.strands(entries["curly"][0]),
                                                  camera.P, 192, head=diffusion_head).mask)
    sources = {}
    for order in (("curly", "bob", "side_part"), ("bob", "side_part", "curly")):
        monkeypatch.setattr(retrieval, "rank_hairstyles",
                            lambda *a, order=order, **k: ranked(*order))
        result = fit_hairstyle(region, camera, diffusion_head, library, n_strands=300,
                               n_guides=60)
        sources[order[0]] = {s.rsplit("-", 1)[0] for s in result.guide_sources}
        assert len(result.strands) > 0 and np.isfinite(result.strands.points).all()
    assert sources["curly"] == {"curly"}
    assert sources["bob"] == {"bob", "side_part"}


def test_winners_of_other_lengths_are_not_blended():
    """Each densified strand takes one winner's lengths: a long and a short winner
    would make a patchwork of lengths, so they are not blended; near-equal ones are."""
    import numpy as np

    from struct2hair.fitted import BLEND_LENGTH_RATIO
    from struct2hair.retrieval import RetrievalLibrary

    def strands(length):
        t = np.linspace(0.0, length, 8)
        one = np.stack([np.zeros_like(t), -t, np.zeros_like(t)], 1)
        return np.repeat(one[None], 4, axis=0)

    lengths = (0.30, 0.30 * (BLEND_LENGTH_RATIO - 0.02), 0.30 * (BLEND_LENGTH_RATIO + 0.05))
    library = RetrievalLibrary(np.stack([strands(x) for x in lengths]).astype(np.float32),
                               [{"family": "bob", "seed": 500_000 + i, "params": {}}
                                for i in range(3)], np.arange(4), {})
    best, near, far = (_candidate(i, "bob") for i in range(3))
    assert _blendable(best, near, library) and _blendable(near, best, library)
    assert not _blendable(best, far, library) and not _blendable(far, best, library)
    assert _blendable(best, far)  # without the library only the texture counts


def _hanging_library(lengths, families):
    """A retrieval library of straight strands hanging down from the origin, one
    hairstyle per length (metres)."""
    import numpy as np

    from struct2hair.retrieval import RetrievalLibrary

    def strands(length):
        t = np.linspace(0.0, length, 8)
        one = np.stack([np.zeros_like(t), -t, np.zeros_like(t)], 1)
        return np.repeat(one[None], 4, axis=0)

    return RetrievalLibrary(np.stack([strands(x) for x in lengths]).astype(np.float32),
                            [{"family": f, "seed": 500_000 + i, "params": {}}
                             for i, f in enumerate(families)], np.arange(4), {})


def test_off_the_frame_a_loose_winner_is_grown_and_compared_at_its_family_median():
    """Known answers of the one off-frame length decision: through a camera of 200 px/m
    whose 128-px frame ends 0.32 m below the roots, long_straight seeds 40 and 60 cm
    long hang past it, are grown at the family's median (50 cm) and so blend, which at
    their own lengths they do not; a 20 cm one ends in sight inside the frame and
    keeps its length, as does a cut (its length set by its cut line: scaled wrongly it
    would reach 50 cm and blend) and a winner with no length; at 100 px/m a 66 cm seed
    would reach the frame only at 63 cm, past the family's range, and keeps its
    own."""
    import numpy as np

    from struct2hair.camera import AffineCamera
    from struct2hair.fitted import _unseen_median, family_median_length

    lengths = (0.40, 0.60, 0.20, 0.30, 0.66)
    library = _hanging_library(lengths, ["long_straight"] * 5)
    near = AffineCamera(np.array([[200.0, 0, 0, 64], [0, -200.0, 0, 64]]))
    far = AffineCamera(np.array([[100.0, 0, 0, 64], [0, -100.0, 0, 64]]))
    short, long_, inside = (_candidate(i, "long_straight", length=x)
                            for i, x in enumerate(lengths[:3]))
    cut = _candidate(3, "long_straight", length=0.30, cut_height=-0.22)
    bare = _candidate(3, "long_straight")
    median = family_median_length("long_straight")
    assert median == 0.5
    grown_at = {c.index: _unseen_median(c, library, near, (128, 128))
                for c in (short, long_, inside, cut)}
    assert grown_at == {0: median, 1: median, 2: None, 3: None}
    assert _unseen_median(bare, library, near, (128, 128)) is None
    assert _unseen_median(_candidate(4, "long_straight", length=0.66), library, far,
                          (128, 128)) is None
    assert _blendable(short, long_, library, grown_at=grown_at)
    assert not _blendable(short, long_, library)
    for other in (long_, short):
        assert not _blendable(other, cut, library, grown_at=grown_at)
        assert not _blendable(cut, other, library, grown_at=grown_at)


def test_off_the_frame_a_tied_tail_is_grown_at_its_median_given_that_it_reaches_past():
    """Known answers for a tail: through the same camera the frame's bottom row lies
    0.315 m below the roots, so a tied_back strand of arc T with a tail t is seen
    crossing it once its tail is t + 0.315 - T long.  The photo's hair runs past the
    frame, so the truth's tail is at least that: it is grown at the median of the
    family's range (18-40 cm) above it.  46 cm with a 38 cm tail reaches at 23.5 cm and
    is grown at 31.75 cm (37.75 cm of arc), 38 cm with a 31 cm tail at 32.25 cm (39.25
    cm), so they blend, which at their own lengths they do not; a tail ending inside
    the frame (30 cm with a 36 cm tail) is lengthened to reach past it (38.75 cm); one
    that cannot reach within the range keeps its own; a bun's coil never hangs."""
    import numpy as np

    from struct2hair.camera import AffineCamera
    from struct2hair.fitted import (
        _grown_length,
        _unseen_median,
        _unseen_parameter,
        family_median_length,
    )

    assert abs(family_median_length("tied_back", "tail_length") - 0.29) < 1e-9
    # A bun's tail is wound into its knot: 2 pi bun_radius times the turns, the middle of
    # both ranges (2.2-3.2 cm, 1.4-2.2 turns).
    assert abs(family_median_length("bun", "tail_length") - 2 * math.pi * 0.027 * 1.8) < 1e-9
    library = _hanging_library((0.46, 0.38, 0.30, 0.02, 0.45),
                               ["tied_back"] * 4 + ["bun"])
    near = AffineCamera(np.array([[200.0, 0, 0, 64], [0, -200.0, 0, 64]]))
    tied = {"ponytail": 1.0, "tie_height": 0.0}
    first = _candidate(0, "tied_back", **tied, tail_length=0.38)
    second = _candidate(1, "tied_back", **tied, tail_length=0.31)
    inside = _candidate(2, "tied_back", **tied, tail_length=0.36)
    unreachable = _candidate(3, "tied_back", **tied, tail_length=0.12)
    bun = _candidate(4, "bun", **tied, bun=1.0, tail_length=0.3)
    # A tail changes each strand by its difference, scalp hair in proportion.
    assert abs(_grown_length(0.46, "tail_length", 0.38, 0.29) - 0.37) < 1e-9
    assert abs(_grown_length(0.46, "length", 0.38, 0.29) - 0.46 * 0.29 / 0.38) < 1e-9
    # A tie coiled to a bun never hangs, whatever its family.
    assert _unseen_parameter({**tied, "bun": 1.0}) is None
    assert _unseen_parameter(tied) == "tail_length" and _unseen_parameter({}) == "length"
    grown_at = {c.index: _unseen_median(c, library, near, (128, 128))
                for c in (first, second, inside, unreachable, bun)}
    expected = {0: 0.3175, 1: 0.3225, 2: 0.3875}
    for index, value in expected.items():
        assert abs(grown_at[index] - value) < 1e-6, (index, grown_at[index])
    # 2 cm with a 12 cm tail would reach the frame at a 41.5 cm tail, past the range.
    assert grown_at[3] is None and grown_at[4] is None
    assert _blendable(first, second, library, grown_at=grown_at)
    assert not _blendable(first, second, library)
    # The same strands as loose hair scale in proportion instead: 46 cm at a 35 cm
    # length reaches at 24 cm, below the long_straight range, so is grown to its
    # median (50 cm) and hangs 66 cm, past 1.15 x 39 cm.
    loose = _candidate(0, "long_straight", length=0.35)
    assert _unseen_median(loose, library, near, (128, 128)) == 0.5
    assert not _blendable(loose, second, library, grown_at={0: 0.5, 1: grown_at[1]})


def test_off_the_frame_loose_hair_seen_ending_inside_it_keeps_its_length(diffusion_head):
    """An asymmetric cut whose long side runs off the frame while its short side ends
    in sight: the photo shows where that hair ends, and the winner keeps its length;
    the same tips hidden behind the head do not count, and the cut is grown at the
    family's median like any loose hair running off the frame."""
    import numpy as np

    from struct2hair.camera import AffineCamera
    from struct2hair.fitted import SEEN_ENDING_SHARE, _unseen_median
    from struct2hair.retrieval import HeadOccluder, RetrievalLibrary

    near = AffineCamera(np.array([[200.0, 0, 0, 64], [0, -200.0, 0, 64]]))

    def hanging(x, z, length):
        t = np.linspace(0.0, length, 8)
        return np.stack([np.full_like(t, x), -t, np.full_like(t, z)], 1)

    def library_of(z_short):
        # Two long strands beside the head running off the frame, two short ones
        # ending inside it, in front of the face or behind the head.
        long_ = [hanging(0.2, 0.0, 0.60), hanging(0.22, 0.0, 0.60)]
        short = [hanging(0.0, z_short, 0.12), hanging(0.01, z_short, 0.12)]
        return RetrievalLibrary(np.stack([np.stack(long_ + short)]).astype(np.float32),
                                [{"family": "asymmetric", "seed": 500_000, "params": {}}],
                                np.arange(4), {})

    cut = _candidate(0, "asymmetric", length=0.30)
    assert 0.5 >= SEEN_ENDING_SHARE
    # In sight: half the tips end inside the frame, the winner keeps its own length,
    # with the head as occluder too.
    occluder = HeadOccluder(diffusion_head, near, (128, 128))
    assert _unseen_median(cut, library_of(0.3), near, (128, 128)) is None
    assert _unseen_median(cut, library_of(0.3), near, (128, 128), occluder=occluder) is None
    # Behind the head (its silhouette covers the image's centre, its front surface
    # lies in front of z = -0.3): hidden, so only the frame decides: the long side
    # reaches it at a length of 16 cm, below the range's 22 cm, so the median.
    behind = library_of(-0.3)
    assert occluder.hidden(near.project(behind.points[0][2:, -1].astype(np.float64)),
                           np.array([-0.3, -0.3])).all()
    assert abs(_unseen_median(cut, behind, near, (128, 128), occluder=occluder)
               - 0.285) < 1e-9


def test_fit_hairstyle_off_the_frame_blends_one_length_only(diffusion_head, monkeypatch):
    """Wiring: with the photo's hair running off the frame's bottom, a shoulder-length
    near-tie of a very long winner is left out of the guides, and a second very long
    seed (another length in the library, the same median) is kept."""
    import numpy as np

    import struct2hair.fitted as fitted
    import struct2hair.retrieval as retrieval
    from struct2hair.eval_set import eval_camera

    library = retrieval.build_retrieval_library(diffusion_head, count=4, n_strands=60,
                                                n_points=12,
                                                families=("very_long", "shoulder_length"),
                                                progress=False)
    by_family = {}
    for i, e in enumerate(library.entries):
        by_family.setdefault(e["family"], []).append((i, e))
    (a, ea), (b, eb) = by_family["very_long"][:2]
    (c, ec) = by_family["shoulder_length"][0]
    stored = sorted(fitted._mean_length(library, i) for i in (a, b))
    assert stored[1] > fitted.BLEND_LENGTH_RATIO * stored[0]  # apart at their own lengths
    ranked = [Candidate(i, e["family"], e["seed"], e["params"], 0.1 + 0.001 * k, 0.1, 10.0, 2)
              for k, (i, e) in enumerate(((a, ea), (c, ec), (b, eb)))]
    monkeypatch.setattr(retrieval, "rank_hairstyles", lambda *a, **k: ranked)
    camera = eval_camera(128)
    region = np.zeros((128, 128), bool)
    region[20:, 30:98] = True                      # down to the frame's bottom edge
    result = fitted.fit_hairstyle(region, camera, diffusion_head, library, n_strands=200,
                                  n_guides=40, n_combine=3)
    assert {s.rsplit("-", 1)[0] for s in result.guide_sources} == {"very_long"}
    assert len({s for s in result.guide_sources}) == 2


def test_winners_are_different_hairstyles_and_their_sources_name_the_tuck(
        diffusion_head, monkeypatch):
    """A hairstyle's swept-back variants rank side by side: the winners take its best
    variant once, the next slot goes to another hairstyle, and the guides' sources say
    which variant grew them."""
    import numpy as np

    import struct2hair.fitted as fitted
    import struct2hair.retrieval as retrieval
    from struct2hair.eval_set import eval_camera
    from struct2hair.retrieval import build_retrieval_library

    library = build_retrieval_library(diffusion_head, count=2, n_strands=60, n_points=12,
                                      families=("bob", "side_part"), progress=False)
    entries = {e["family"]: (i, e) for i, e in enumerate(library.entries)}

    def cand(family, tuck, k):
        i, e = entries[family]
        return Candidate(i, family, e["seed"], e["params"], 0.1 + 0.001 * k, 0.1, 10.0, 2,
                         tuck)

    ranked = [cand("bob", "both", 0), cand("bob", "left", 1), cand("bob", "none", 2),
              cand("side_part", "none", 3)]
    monkeypatch.setattr(retrieval, "rank_hairstyles", lambda *a, **k: ranked)
    monkeypatch.setattr(fitted, "BLEND_LENGTH_RATIO", 100.0)
    camera = eval_camera(128)
    region = np.zeros((128, 128), bool)
    region[20:70, 30:98] = True
    result = fitted.fit_hairstyle(region, camera, diffusion_head, library, n_strands=200,
                                  n_guides=40, n_combine=2)
    bob, side = entries["bob"][1]["seed"], entries["side_part"][1]["seed"]
    assert set(result.guide_sources) == {f"bob-{bob}-both", f"side_part-{side}"}
    assert [(c["index"], c["tuck"]) for c in result.candidates] == [
        (entries["bob"][0], "both"), (entries["side_part"][0], "none")]


def test_the_photo_shows_the_hair_ends_only_where_its_region_clears_the_frame_bottom():
    """A region that runs off the frame's bottom edge does not show how long the hair
    hangs below it."""
    import numpy as np

    from struct2hair.fitted import FRAME_BOTTOM_SHARE, _ends_in_frame

    region = np.zeros((200, 100), bool)
    region[20:150, 30:70] = True
    assert _ends_in_frame(region)
    region[:200 - int(round(FRAME_BOTTOM_SHARE * 200)) + 1, 30:70] = True
    assert not _ends_in_frame(region)
    assert not _ends_in_frame((region * 255).astype(np.uint8))


def test_hair_running_off_the_frame_hangs_to_its_familys_median_length(diffusion_head):
    """Known answer: a long straight hairstyle grown at its family's median length with
    no length field over the scalp, framed so that the photo cuts it off below the chin,
    and a library holding the same hairstyle at its own (seed's) length and field.
    Nothing below the frame tells the lengths or the field apart, so the result hangs to
    the median length without the seed's field (the least expected error of both),
    within 2.5 cm of the truth, where the library's length was far off and its field
    alone 3 cm; framed so that the photo shows the ends, the winner keeps its own
    length."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.evaluation import strand_length_error_mm
    from struct2hair.fitted import _ends_in_frame, family_median_length, fit_hairstyle
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth
    from struct2hair.retrieval import build_retrieval_library

    head = diffusion_head
    library = build_retrieval_library(head, count=1, n_strands=100, n_points=16,
                                      families=("long_straight",), progress=False)
    entry = library.entries[0]
    median = family_median_length("long_straight")
    assert median == 0.5
    truth, _ = generate_hairstyle("long_straight", head, seed=entry["seed"],
                                  params={**entry["params"], "length": median,
                                          "length_variation": 0.0}, n_strands=600)
    own, _ = generate_hairstyle("long_straight", head, seed=entry["seed"],
                                params=entry["params"], n_strands=600)
    field, _ = generate_hairstyle("long_straight", head, seed=entry["seed"],
                                  params={**entry["params"], "length": median},
                                  n_strands=600)
    # The library's own length and its own field are far from the truth's (else the
    # test shows nothing).
    assert strand_length_error_mm(truth, own)["mean_abs"] > 60.0
    assert strand_length_error_mm(truth, field)["mean_abs"] > 30.0

    size = 160
    for fraction, cut_off in ((0.55, True), (0.2, False)):
        camera = eval_camera(size, head_height_fraction=fraction)
        region = hair_region_mask(render_ground_truth(truth, camera.P, size, head=head).mask)
        assert _ends_in_frame(region) is not cut_off
        result = fit_hairstyle(region, camera, head, library, n_strands=600, n_guides=60)
        if cut_off:
            assert result.meta["length_prior"] == [
                {"source": f"long_straight-{entry['seed']}", "parameter": "length",
                 "length": entry["params"]["length"], "median": median}]
            assert strand_length_error_mm(truth, result.strands)["mean_abs"] < 25.0
        else:
            assert result.meta["length_prior"] == []


def test_a_bun_is_grown_with_its_familys_median_wound_length(diffusion_head):
    """Known answer: a bun whose library seed winds 1.4 turns round its knot, and a
    truth that is the same bun with the family's median tail wound into it.  No view
    shows how much hair a knot holds, so the result winds the median: within 2.5 cm of
    the truth's lengths, where the library's own tail is more than 4 cm off."""
    import numpy as np

    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.evaluation import strand_length_error_mm
    from struct2hair.fitted import family_median_length, fit_hairstyle
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth
    from struct2hair.retrieval import build_retrieval_library

    head = diffusion_head
    library = build_retrieval_library(head, count=1, n_strands=100, n_points=16,
                                      families=("bun",), progress=False)
    entry = library.entries[0]
    entry["params"]["tail_length"] = 2 * np.pi * entry["params"]["bun_radius"] * 1.4
    wound = family_median_length("bun", "tail_length")
    truth, _ = generate_hairstyle("bun", head, seed=entry["seed"],
                                  params={**entry["params"], "tail_length": wound},
                                  n_strands=600)
    own, _ = generate_hairstyle("bun", head, seed=entry["seed"], params=entry["params"],
                                n_strands=600)
    assert strand_length_error_mm(truth, own)["mean_abs"] > 40.0
    camera = eval_camera(160, head_height_fraction=0.3)
    region = hair_region_mask(render_ground_truth(truth, camera.P, 160, head=head).mask)
    result = fit_hairstyle(region, camera, head, library, n_strands=600, n_guides=60)
    assert result.meta["length_prior"] == [
        {"source": f"bun-{entry['seed']}", "parameter": "tail_length",
         "length": entry["params"]["tail_length"], "median": wound}]
    assert strand_length_error_mm(truth, result.strands)["mean_abs"] < 25.0


def test_the_reach_past_the_frame_is_where_hair_is_seen_crossing_its_bottom_row():
    """Known answers of ``_frame_reach`` through a 200 px/m camera whose 128-px frame's
    last row lies 0.315 m below the roots: a 40 cm strand stored at a length of 0.40 m
    crosses at 31.5 cm of its arc, so a length of 0.315 m reaches (scalp hair scales in
    proportion); a 20 cm one at the same length crosses 11.5 cm on past its tip, so a
    length of 0.63 m reaches; hanging beside the frame (its crossing left of the
    frame's first column) it is not seen and nothing reaches; a tail reaches by the
    difference."""
    import numpy as np

    from struct2hair.camera import AffineCamera
    from struct2hair.fitted import _frame_reach

    near = AffineCamera(np.array([[200.0, 0, 0, 64], [0, -200.0, 0, 64]]))

    def hanging(x, length):
        t = np.linspace(0.0, length, 8)
        return np.stack([np.full_like(t, x), -t, np.zeros_like(t)], 1)[None]

    for length in (0.40, 0.20):
        reach = _frame_reach(hanging(0.0, length), "length", 0.40, near, (128, 128), None)
        assert abs(reach - 0.40 * 0.315 / length) < 1e-6
    assert _frame_reach(hanging(-0.4, 0.40), "length", 0.40, near, (128, 128),
                        None) == float("inf")
    tail = _frame_reach(hanging(0.0, 0.46), "tail_length", 0.38, near, (128, 128), None)
    assert abs(tail - (0.38 + 0.315 - 0.46)) < 1e-6


def test_each_winner_is_warped_onto_the_region_on_its_own(diffusion_head):
    """A bob that already fills the region blended with a long cut that overshoots it:
    warped together, the union's outline pulled the bob in (its own silhouette IoU
    0.96 → 0.85); warped one by one, the bob keeps its fit and the long cut is pulled
    onto the region."""
    import numpy as np

    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.evaluation import mask_iou
    from struct2hair.fitted import _deform_each
    from struct2hair.render import render_ground_truth
    from struct2hair.retrieval import HeadOccluder, build_retrieval_library, hair_silhouette
    from struct2hair.strands import Strands

    head = diffusion_head
    library = build_retrieval_library(head, count=2, n_strands=300, n_points=16,
                                      families=("bob", "long_straight"), progress=False)
    camera = eval_camera(192)
    bob, long_cut = library.strands(0), library.strands(1)
    region = hair_region_mask(render_ground_truth(bob, camera.P, 192, head=head).mask)
    occluder = HeadOccluder(head, camera, (192, 192))

    def iou(strands):
        return mask_iou(hair_silhouette(strands, camera, (192, 192), occluder=occluder),
                        region)

    union = Strands.from_array(np.concatenate([bob.points.reshape(len(bob), -1, 3),
                                               long_cut.points.reshape(len(long_cut), -1,
                                                                       3)]))
    warped, info = _deform_each(union, [len(bob), len(long_cut)], camera, region, head)
    parts = warped.points.reshape(len(warped), -1, 3)
    assert np.array_equal(parts[:, 0], union.points.reshape(len(union), -1, 3)[:, 0])
    assert iou(Strands.from_array(parts[:len(bob)])) >= iou(bob) - 0.02 > 0.9
    assert iou(Strands.from_array(parts[len(bob):])) > iou(long_cut) + 0.15
    assert len(info["per_winner"]) == 2 and info["iou_after"] == info["per_winner"][0][
        "iou_after"]


def test_a_guides_flow_error_is_its_angle_to_the_map_where_the_photo_sees_it(
        diffusion_head):
    """Known answers: a horizontal guide over a map of 0 rad is 0° off, over a map of
    π/6 30°, a vertical one 90°; off the hair region or behind the head it is unseen."""
    import numpy as np

    from struct2hair.eval_set import eval_camera
    from struct2hair.fitted import _guide_flow_error
    from struct2hair.retrieval import HeadOccluder, unproject_points

    camera = eval_camera(192)
    occluder = HeadOccluder(diffusion_head, camera, (192, 192))
    t = np.linspace(0.0, 1.0, 12)

    def guide(u0, v0, du, dv, depth):
        uv = np.column_stack([u0 + du * t, v0 + dv * t])
        return unproject_points(camera, uv, np.full(len(t), depth))

    guides = np.stack([guide(60, 80, 60, 0, 1.0),     # horizontal, in front of the head
                       guide(96, 40, 0, 60, 1.0),     # vertical
                       guide(60, 180, 60, 0, 1.0),    # horizontal, off the region
                       guide(70, 100, 50, 0, -1.0)])  # horizontal, behind the head
    region = np.ones((192, 192), bool)
    region[170:] = False
    confidence = np.ones((192, 192))
    err = _guide_flow_error(guides, camera, np.zeros((192, 192)), confidence, region,
                            occluder)
    assert abs(err[0]) < 1e-6 and abs(err[1] - 90.0) < 1e-6
    assert np.isnan(err[2]) and np.isnan(err[3])
    tilted = _guide_flow_error(guides[:1], camera, np.full((192, 192), np.pi / 6),
                               confidence, region, occluder)
    assert abs(tilted[0] - 30.0) < 1e-6


def test_a_root_goes_to_the_winner_whose_guides_there_follow_the_photo():
    """Two winners of equal weight disagree: the first follows the photo on the left
    (5° against 35°), the second on the right.  Each root's draw favours the one that
    fits near it by exp(-30 / FLOW_SHARE_DEG); a winner the photo sees nowhere keeps
    its weight."""
    import numpy as np

    from struct2hair.fitted import FLOW_SHARE_DEG, _flow_shares

    rng = np.random.default_rng(3)
    roots = rng.normal(size=(400, 3))
    roots /= np.linalg.norm(roots, axis=1, keepdims=True)
    left = roots[:, 0] < 0
    errors = [np.where(left, 5.0, 35.0), np.where(left, 35.0, 5.0), np.full(400, np.nan)]
    weights = np.array([0.4, 0.4, 0.2])
    shares = _flow_shares([roots, roots, roots], errors, weights)(roots)
    far = np.abs(roots[:, 0]) > 0.3   # all 8 nearest guides on the root's own side
    ratio = np.exp(-30.0 / FLOW_SHARE_DEG)
    assert np.allclose(shares[far & left, 0], 0.4)
    assert np.allclose(shares[far & left, 1], 0.4 * ratio)
    assert np.allclose(shares[far & ~left, 0], 0.4 * ratio)
    assert np.allclose(shares[far & ~left, 1], 0.4)
    assert np.allclose(shares[:, 2], 0.2)
