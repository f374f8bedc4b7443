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
from struct2hair.retrieval import CURL_WAVELENGTH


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
    """The fitted method ranks by the refined 4 px map and measures curls on the
    unrefined 8 px one (what reaches ``fit_hairstyle`` is compared bit for bit with
    both maps filtered here); ``orientation_wavelength`` overrides the ranking's; the
    wavelengths used are recorded in the HSD; the thesis method's default stays 8 px
    (its stages are checked bit for bit in test_pipeline)."""
    import struct2hair.fitted as fitted
    from struct2hair.errors import InputError
    from struct2hair.retrieval import build_retrieval_library

    assert CURL_WAVELENGTH == 8.0 and orient.DEFAULT_WAVELENGTH == 8.0
    assert PipelineOptions().orientation_wavelength is None
    with pytest.raises(InputError, match="orientation_wavelength"):
        PipelineOptions.parse(orientation_wavelength=1.0)
    with pytest.raises(InputError, match="refine_passes"):
        PipelineOptions.parse(refine_passes=6)  # refine_orientation's own limit
    library = build_retrieval_library(diffusion_head, count=3, n_strands=100, n_points=16,
                                      families=("ponytail", "bun", "bob"), progress=False)
    case = gathered_caps[0]
    seen = []
    real_fit = fitted.fit_hairstyle

    def spy(*args, **kwargs):
        seen.append((kwargs["theta"], kwargs["curl_field"]))
        return real_fit(*args, **kwargs)

    monkeypatch.setattr(fitted, "fit_hairstyle", spy)
    pipe = Pipeline(head=diffusion_head, retrieval=library,
                    options={"n_strands": 1000, "n_strokes": 12, "method": "fitted"})
    result = pipe.run(case.portrait, trimap=case.trimap, camera=case.camera)
    hair = result.region.mask.astype(bool)
    fine = orient.orientation_map(result.image, hair, wavelength=ORIENTATION_WAVELENGTH)
    coarse = orient.orientation_map(result.image, hair, wavelength=CURL_WAVELENGTH,
                                    refine_passes=0)
    (theta, (curl_theta, curl_confidence)), = seen
    np.testing.assert_array_equal(theta, fine.theta)
    np.testing.assert_array_equal(curl_theta, coarse.theta)
    np.testing.assert_array_equal(curl_confidence, coarse.confidence)
    assert result.hsd.meta["orientation"] == {
        "method": "gabor", "wavelength": ORIENTATION_WAVELENGTH,
        "curl_wavelength": CURL_WAVELENGTH}
    seen.clear()
    result = pipe.run(case.portrait, trimap=case.trimap, camera=case.camera,
                      options={"n_strands": 1000, "n_strokes": 12, "method": "fitted",
                               "orientation_wavelength": 6.0})
    (theta, _), = seen
    np.testing.assert_array_equal(
        theta, orient.orientation_map(result.image, hair, wavelength=6.0).theta)
    assert result.hsd.meta["orientation"]["wavelength"] == 6.0
