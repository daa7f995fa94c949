"""The ablation on a local Ray cluster: two tiny trials run, a rerun skips them, bad input exits 2."""

import json
import os

import pytest
from conftest import TINY, tiny_config

from hopftrack.errors import UsageError
from hopftrack.experiments.ablation import collect, plan, run_ablation
from hopftrack.experiments.report import write_report


@pytest.mark.slow
def test_two_trials_on_local_ray_then_rerun_skips_them(tmp_path):
    base = tiny_config(**{"runner.eval_every": 1, "runner.eval_seconds": 0.2})
    out = str(tmp_path / "abl")
    trials = plan(["full", "original"], 1)
    first = run_ablation(out, trials, base, eval_seconds=0.3, cpus_per_trial=1, progress=False)
    assert sorted(first["ran"]) == ["full-0", "original-0"] and first["skipped"] == []
    for name in ("full-0", "original-0"):
        res = json.load(open(os.path.join(out, name, "eval.json")))
        assert len(res["speeds"]) == 6 and res["method"] == name.split("-")[0]
    stamp = os.path.getmtime(os.path.join(out, "full-0", "eval.json"))
    again = run_ablation(out, trials, base.replace(**{"runner.save_every": 5}), eval_seconds=0.3, progress=False)
    assert again["ran"] == [] and sorted(again["skipped"]) == ["full-0", "original-0"]
    assert os.path.getmtime(os.path.join(out, "full-0", "eval.json")) == stamp
    # a trial stored with another configuration is not "finished": refused, or rerun on request
    other = base.replace(steps=3 * 16 * 8)
    with pytest.raises(UsageError, match="another configuration"):
        run_ablation(out, trials, other, eval_seconds=0.3, progress=False)
    assert os.path.getmtime(os.path.join(out, "full-0", "eval.json")) == stamp
    agg = collect(out, ["full", "original"], 1)
    md = tmp_path / "RESULTS.md"
    md.write_text("# R\n<!-- ablation:begin -->\nold\n<!-- ablation:end -->\n\n## Discussion\nkept\n")
    table = write_report(agg, out, 1, TINY["steps"], "hopftrack ablate ...", str(md))
    text = md.read_text()
    assert "0.041" in table and "original PMTG" in table and "kept" in text and "old" not in text
    assert os.path.isfile(os.path.join(out, "per_speed.png")) and os.path.isfile(os.path.join(out, "learning_curves.png"))
    # learning curves from the periodic evaluation: one point per iteration (eval_every 1)
    assert [len(c) for c in agg["full"]["eval_curves"]] == [2] and "steps to <= 0.041" in table
    assert agg["full"]["lr_floor_fraction_per_seed"][0] is not None


def test_plan_refuses_unknown_methods_and_zero_seeds():
    with pytest.raises(UsageError):
        plan(["full", "magic"], 1)
    with pytest.raises(UsageError):
        plan(["full"], 0)
    assert len(plan(["original", "shaping", "symmetry", "full"], 3)) == 12
    with pytest.raises(UsageError, match="--first-seed"):
        plan(["full"], 2, -1)


def test_first_seed_plans_and_collects_seeds_that_chose_nothing(tmp_path):
    """``--first-seed 2000 --seeds 2``: trials full-2000 and full-2001, aggregated as such."""
    trials = plan(["full"], 2, 2000)
    assert [t.name for t in trials] == ["full-2000", "full-2001"]
    for t, err in zip(trials, (0.02, 0.04)):
        os.makedirs(tmp_path / t.name)
        speeds = [{"target": v, "tracking_error": err, "amplitude": 0.2, "period": 0.3} for v in (0.2, 0.6)]
        (tmp_path / t.name / "eval.json").write_text(json.dumps(
            {"tracking_error": err, "yaw_deviation": 0.001, "falls": 0, "speeds": speeds}))
    agg = collect(str(tmp_path), ["full"], 2, 2000)
    assert agg["full"]["seeds"] == [2000, 2001]
    assert agg["full"]["tracking_error_per_seed"] == [0.02, 0.04]
    assert agg["full"]["tracking_error_mean"] == pytest.approx(0.03)


@pytest.mark.parametrize("args", [
    ("--methods", "full,magic"),
    ("--seeds", "0"),
    ("--out", "/proc/hopftrack-ablation"),
    ("--steps", "-1"),
    ("--config", "{not json"),
    ("--config", '{"ppo": {"num_mini_batches": "x"}}'),
    ("--methods", ""),
    ("--methods", "full,,original"),
    ("--results", "README.md/x.md"),
    ("--eval-seconds", "inf"),
    ("--first-seed", "-3"),
    ("--first-seed", "x"),
])
def test_ablate_bad_input_is_one_line_exit_2(args, cli, tmp_path):
    p = cli("ablate", "--steps", "256", "--out", tmp_path / "abl", *args)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "abl").exists()
