"""Held-out checks of the evaluation set: they must fire when a case leaks into the CHS
database, by name, by (family, seed) or by parameters."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair.chs import build_chs_database, default_chs_database
from struct2hair.errors import InputError
from struct2hair.eval_set import (
    EVAL_SEED_BASE,
    check_held_out,
    eval_case_plan,
    leave_family_out,
)
from struct2hair.library import FAMILIES


@pytest.fixture(scope="module")
def tiny_default(tmp_path_factory):
    """The default database at seed 90 (sources ``fam_000`` grown from seed 900000, the
    seed of evaluation case 0) and at seed 0, tiny: one 40-strand hairstyle per family."""
    folder = tmp_path_factory.mktemp("chs")
    kw = dict(per_family=1, n_strands=40, k=2, m=4, progress=False, jobs=1)
    return (default_chs_database(folder, seed=90, **kw), default_chs_database(folder, seed=0,
                                                                               **kw))


def test_plan_matches_the_rendered_set(tmp_path):
    from struct2hair.eval_set import make_eval_set

    index = make_eval_set(tmp_path, count=2, size=64, n_strands=30, progress=False)
    plan = eval_case_plan(2)
    for meta, planned in zip(index, plan, strict=True):
        assert (meta["family"], meta["seed"], meta["source"]) == (
            planned["family"], planned["seed"], planned["source"])
        assert meta["parameters"] == planned["parameters"]


def test_default_database_records_provenance(tiny_default):
    leaky, _ = tiny_default
    prov = leaky.meta["provenance"]
    assert set(prov) == set(leaky.sources.tolist())
    assert {p["family"] for p in prov.values()} == set(FAMILIES)
    assert prov[f"{FAMILIES[0]}_000"]["seed"] == EVAL_SEED_BASE


def test_check_fires_when_the_database_shares_a_seed_with_a_case(tiny_default):
    leaky, clean = tiny_default
    plan = eval_case_plan(len(FAMILIES) * 2)
    # Database source "buzz_000" (seed 900000) is evaluation case_000 under another name.
    with pytest.raises(InputError, match=f"seed {EVAL_SEED_BASE}"):
        check_held_out(leaky, plan)
    check_held_out(clean, plan)  # seeds 0..: held out, no error


def test_check_fires_on_same_parameters_and_same_name():
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle

    case = eval_case_plan(1)[0]
    strands, _ = generate_hairstyle(case["family"], standard_head(), seed=1, n_strands=30)
    copied = {k: v for k, v in case["parameters"].items() if k not in ("family", "seed")}
    db = build_chs_database([("mine", strands)], k=2, m=4, progress=False,
                            provenance={"mine": {"family": case["family"], "seed": 12345,
                                                 "parameters": copied}})
    with pytest.raises(InputError, match="same .* parameters"):
        check_held_out(db, [case])
    # Nudging one parameter makes it another hairstyle.
    other = dict(copied, length=copied["length"] * 1.01)
    db.meta["provenance"]["mine"]["parameters"] = other
    check_held_out(db, [case])
    named = build_chs_database([(case["source"], strands)], k=2, m=4, progress=False,
                               provenance={case["source"]: {"family": "bob", "seed": 1,
                                                            "parameters": {}}})
    with pytest.raises(InputError, match="same name"):
        check_held_out(named, [case["source"]])


def test_unknown_provenance_cannot_pass_silently():
    rng = np.random.default_rng(0)
    from struct2hair.strands import Strands

    roots = 0.09 * rng.normal(size=(20, 3))
    hair = Strands.from_list([r + np.outer(np.linspace(0, 0.1, 8), [0, -1, 0]) for r in roots])
    db = build_chs_database([("anon", hair)], k=2, m=4, progress=False)
    with pytest.raises(InputError, match="no recorded provenance"):
        check_held_out(db, eval_case_plan(2))
    check_held_out(db, eval_case_plan(2), allow_unknown=True)


def test_leave_family_out_drops_exactly_that_family(tiny_default):
    _, clean = tiny_default
    family = FAMILIES[3]
    rest = leave_family_out(clean, family)
    fams = {rest.meta["provenance"][s]["family"] for s in rest.sources.tolist()}
    assert fams == set(FAMILIES) - {family}
    assert len(rest) == len(clean) - len(clean.indices_of(f"{family}_000"))
    assert set(rest.meta["provenance"]) == set(rest.sources.tolist())
