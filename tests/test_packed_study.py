"""The paper's Table 4 (method.md §8): degrees of anisotropy of packed specimens per law.

CI runs a reduced study (3 mm cube, ~310 spheres, 4 replicates) and checks the
paper's main finding, the ordering on-off > linear ~ spherical > Hankinson for
E_i/E_j (and on-off > Hankinson > linear, spherical for E_i/E_k). The
paper-size study (10 mm, 10 replicates) is marked slow.
"""

import pytest

from orthodem.schemas.spec import parse_spec
from orthodem.service.study.driver import run_study

PAPER = {"on_off": (3.56, 7.03), "hankinson": (1.55, 3.27), "linear": (2.18, 2.39), "spherical": (2.02, 2.17)}
LAWS = list(PAPER)


def anisotropy(law, size, replicates, device):
    spec = parse_spec({"name": law, "specimen": {"size": size, "replicates": replicates},
                       "bonds": {"law": law}, "tests": {"off_axis_deg": [], "small_strain": None}})
    result = run_study(spec, device=device).result.json_dict()
    assert all(r["converged"] for r in result["runs"])
    assert len(result["specimens"]) == replicates
    return result["anisotropy"]


def check_ordering(a):
    ij = {law: a[law]["Ei_Ej"] for law in LAWS}
    ik = {law: a[law]["Ei_Ek"] for law in LAWS}
    assert ij["on_off"] > max(ij["linear"], ij["spherical"]) > min(ij["linear"], ij["spherical"]) > ij["hankinson"]
    assert abs(ij["linear"] - ij["spherical"]) < 0.25 * ij["linear"]        # linear ~ spherical
    assert ik["on_off"] > ik["hankinson"] > max(ik["linear"], ik["spherical"])


def test_reduced_table4_ordering(device):
    # 4 replicates: at 3 mm one packing's E_i/E_j scatters by 0.3-0.5 (Hankinson 1.80 +- 0.53 over 8
    # seeds), so the mean of 4 is within the +-50 % band by 3 standard errors; every law is read on
    # the same packings, so the ordering does not depend on the draw
    a = {law: anisotropy(law, 0.003, 4, device) for law in LAWS}
    check_ordering(a)
    for law in LAWS:  # loose: a 3 mm cube is far from the paper's 10 mm one
        assert a[law]["Ei_Ej"] == pytest.approx(PAPER[law][0], rel=0.5)
        assert a[law]["Ei_Ek"] == pytest.approx(PAPER[law][1], rel=0.5)


@pytest.mark.slow
def test_paper_size_table4(device):
    a = {law: anisotropy(law, 0.01, 10, device) for law in LAWS}
    check_ordering(a)
    for law in LAWS:
        print(law, a[law])
