"""Sequential renders (`run --sequential`, harness/transport/sequential.py): looks of growing spp
that stop once the block and image tests decide, with alpha-spending over the pre-set looks."""
import pytest

from harness import session
from harness.transport.sequential import BLOCK_TARGET, IMAGE_TARGET

CASES = """
[[case]]
id = "seq-furnace-path"
estimator = "transport"
scene = "furnace"
method = "path"
spp = 1024

[[case]]
id = "seq-box-furnace-light"
estimator = "transport"
scene = "box-furnace"
method = "light"
spp = 1024

[[case]]
id = "seq-furnace-rr-broken"
estimator = "transport"
scene = "furnace"
method = "path"
spp = 1024
defect = "rr_no_division"
expect = "fail"

[[case]]
id = "seq-cornell-nee"
estimator = "transport"
scene = "cornell-box"
method = "path_nee"
spp = 16

[[case]]
id = "seq-cornell-path"
estimator = "transport"
scene = "cornell-box"
method = "path"
spp = 16
agrees_with = "seq-cornell-nee"
"""


@pytest.fixture(scope="module")
def result(tmp_path_factory, device):
    f = tmp_path_factory.mktemp("seq") / "cases.toml"
    f.write_text(CASES)
    fixed = session.run([str(f)], seed=3, device=device)
    return session.run([str(f)], seed=3, device=device, sequential=True), fixed


def test_sequential_renders_stop_when_decided(result):
    r, fixed = result
    c = {x["id"]: x for x in r["cases"]}
    assert all(x["verdict"] == "pass" for x in r["cases"])        # the twin's expected failure included
    furnace = c["seq-furnace-path"]["sequential"]
    # the furnace's variance is tiny: the first look (1024/8 spp) resolves 5 % a block, 0.5 % the image
    assert furnace["stop"] == "resolved" and furnace["looks"] == [128] and furnace["planned_looks"] == [128, 256, 512, 1024]
    h = furnace["history"][-1]
    assert h["block_detectable"] <= BLOCK_TARGET and h["image_detectable"] <= IMAGE_TARGET
    assert furnace["trials"] == 128 * 32 * 32 and furnace["fixed_trials"] == 1024 * 32 * 32
    # the broken twin: roulette without the division, found at the first look
    broken = c["seq-furnace-rr-broken"]
    assert broken["sequential"]["stop"] == "reject" and broken["sequential"]["spp"] == 128
    assert {k["name"] for k in broken["checks"] if k["outcome"] == "fail"} >= {"blocks", "image"}
    # a splatting render's looks are whole paths per batch (256 batches: 256 spp apart)
    light = c["seq-box-furnace-light"]["sequential"]
    assert light["planned_looks"] == [256, 512, 1024] and light["stop"] in ("resolved", "budget")
    # agreement-only cases run fixed-n, and say why
    for k in ("seq-cornell-nee", "seq-cornell-path"):
        assert c[k]["sequential"] == {"on": False, "reason": "fixed-n: no truth to stop against (agreement checks "
                                                             "compare whole renders)"}
    f = {x["id"]: x for x in fixed["cases"]}
    assert f["seq-furnace-path"]["spp"] == 1024 and f["seq-furnace-path"]["sequential"] == {"on": False}


def test_sequential_p_values_are_spent_over_the_looks(result):
    """Each spent check's p is min(1, K·min over the looks of its fixed-n p), K the planned looks."""
    r, _ = result
    for c in r["cases"]:
        q = c["sequential"]
        if not q["on"]:
            continue
        K = len(q["planned_looks"])
        for name in ("blocks", "image"):
            want = min(1.0, K * min(h[name] for h in q["history"]))
            assert q["p_values"][name] == pytest.approx(want, rel=1e-12, abs=0)
            assert next(k for k in c["checks"] if k["name"] == name)["p_value"] == pytest.approx(want, rel=1e-12, abs=0)


def test_the_summary_reports_the_samples_saved(result):
    from reports.summary import summary_text
    text = summary_text(result[0])
    assert "sequential: 3 cases used" in text and "where fixed-n runs take 3145728" in text
