import json

from tests.helpers import cli


def test_stability_suite(tmp_path):
    """Every hard case behaves as it says: no NaN or Inf, infinite variances reported as such,
    float and double in agreement, and float caught where it breaks down."""
    r = cli("run", "stability", "--json", str(tmp_path / "s.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    cases = {c["id"]: c for c in json.loads((tmp_path / "s.json").read_text())["cases"]}
    for c in cases.values():
        assert c["non_finite"] == 0 and c["description"], c["id"]
    assert cases["stab-inverse-sqrt-uniform"]["variance_outcome"] == "infinite"
    assert cases["stab-float-2^32-trials"]["trials"] >= 2 ** 32
    caught = cases["stab-control-huge-J-float"]
    assert caught["expect"] == "fail" and caught["reasons"]          # it passed by being caught
    agree = {k["name"]: k["outcome"] for k in cases["stab-near-critical-walk-double"]["checks"]}
    assert agree["agreement"] == "pass"


def test_agreement_check_catches_a_disagreeing_pair(tmp_path, device):
    """The broken twin of `agrees_with`: a case 1 % off its partner must fail the agreement check
    (the partner's own checks pass)."""
    from harness.session import run
    p = tmp_path / "pair.toml"
    p.write_text('[[case]]\nid = "a"\nestimator = "uniform"\nintegrand = "x"\n'
                 '[[case]]\nid = "b"\nestimator = "uniform"\nintegrand = "x"\nprecision = "double"\n'
                 'defect = "scaled"\ndefect_size = 0.01\nagrees_with = "a"\n')
    cases = {c["id"]: c for c in run([str(p)], trials=1 << 20, device=device)["cases"]}
    assert cases["a"]["verdict"] == "pass"
    agree = next(k for k in cases["b"]["checks"] if k["name"] == "agreement")
    assert agree["outcome"] == "fail"
