"""The fitted method's orientation map: Chai et al. (2012)'s 4 px Gabor wavelength, with
the curl prior still reading the 8 px unrefined map its thresholds were set on."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair import orientation as orient
from struct2hair.eval_set import load_eval_case, make_eval_set
from struct2hair.evaluation import hair_sale
from struct2hair.fitted import ORIENTATION_WAVELENGTH
from struct2hair.pipeline import Pipeline, PipelineOptions
from struct2hair.retrieval import CURL_WAVELENGTH, photo_curliness


@pytest.fixture(scope="module")
def gathered_caps(tmp_path_factory):
    """A ponytail and a bun held-out portrait, 512², master seed 3 (a tuning seed),
    1,500 strands each: thin caps of hair combed back to a tie."""
    from struct2hair.head import standard_head

    folder = tmp_path_factory.mktemp("caps")
    index = make_eval_set(folder, count=2, seed=3, size=512, n_strands=1500,
                          head=standard_head(), families=("ponytail", "bun"),
                          progress=False)
    return [load_eval_case(folder / m["case"]) for m in index]


def test_a_combed_back_cap_reads_its_strands_at_4_px_not_its_shading(gathered_caps):
    """On a cap combed back to a tie the 8 px bank follows the shading and the outline's
    band (about 24 deg from the true strand directions, measured 24.1 / 24.7), the 4 px
    bank the strands (14.2 / 13.9)."""
    for case in gathered_caps:
        hair = case.trimap >= 128
        truth = case.gt_mask.astype(bool)
        err = {lam: hair_sale(case.gt_orientation,
                              orient.orientation_map(case.portrait, hair,
                                                     wavelength=lam).theta, truth, hair)
               for lam in (orient.DEFAULT_WAVELENGTH, ORIENTATION_WAVELENGTH)}
        assert err[ORIENTATION_WAVELENGTH] < 18.0, (case.meta["family"], err)
        assert err[ORIENTATION_WAVELENGTH] < err[orient.DEFAULT_WAVELENGTH] - 6.0, err


def test_each_method_filters_at_its_own_wavelength(diffusion_head, monkeypatch,
                                                   gathered_caps):
    """The fitted method ranks by a 4 px map and measures curls on an unrefined 8 px one
    (``meta["curl"]`` is that map's incoherence); ``orientation_wavelength`` overrides
    the ranking's; the thesis method's default stays 8 px (its stages are checked bit
    for bit in test_pipeline)."""
    from struct2hair.retrieval import build_retrieval_library

    assert orient.DEFAULT_WAVELENGTH == CURL_WAVELENGTH == 8.0
    assert PipelineOptions().orientation_wavelength is None
    with pytest.raises(Exception, match="orientation_wavelength"):
        PipelineOptions.parse(orientation_wavelength=1.0)
    library = build_retrieval_library(diffusion_head, count=3, n_strands=100, n_points=16,
                                      families=("ponytail", "bun", "bob"), progress=False)
    case = gathered_caps[0]
    calls = []
    real_map = orient.orientation_map

    def spy(image, mask=None, *args, **kwargs):
        if "wavelength" in kwargs:  # not the function's own call on the mask's box
            calls.append((kwargs["wavelength"], kwargs.get("refine_passes")))
        return real_map(image, mask, *args, **kwargs)

    monkeypatch.setattr(orient, "orientation_map", spy)
    pipe = Pipeline(head=diffusion_head, retrieval=library,
                    options={"n_strands": 1000, "n_strokes": 12, "method": "fitted"})
    result = pipe.run(case.portrait, trimap=case.trimap, camera=case.camera)
    assert calls == [(ORIENTATION_WAVELENGTH, 0), (CURL_WAVELENGTH, 0)]
    hair = result.region.mask.astype(bool)
    curl_map = real_map(result.image, hair, wavelength=CURL_WAVELENGTH, refine_passes=0)
    landmarks = case.camera.project(diffusion_head.landmarks)
    expected = photo_curliness(curl_map.theta, hair, landmarks, curl_map.confidence)
    measured = result.fitted.meta["curl"]["incoherence"]
    assert (measured is None and not np.isfinite(expected)) or measured == pytest.approx(
        expected, abs=1e-9)
    calls.clear()
    pipe.run(case.portrait, trimap=case.trimap, camera=case.camera,
             options={"n_strands": 1000, "n_strokes": 12, "method": "fitted",
                      "orientation_wavelength": CURL_WAVELENGTH})
    assert calls == [(CURL_WAVELENGTH, 0)]  # one map serves both at 8 px
