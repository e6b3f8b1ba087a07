"""Report: one row per algorithm x init with the numbers of the summaries it read, beside the
baselines and the paper's claims; bad folders and summaries give clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_plots import make_fake_multirun

from shiprl import report


def _job(algo, init, seed, rate, steps, episode, wall):
    return {"algo": algo, "init": init, "seed": seed, "episodes": 5, "summary": {
        "success_rate": rate, "success_ci95": [rate - 0.05, min(1.0, rate + 0.05)],
        "mean_steps_to_gate": steps, "p95_steps_to_gate": steps and 2 * steps, "wall_time_s": wall,
        "mean_return": 10.0 * seed,
        "first_success_90": {"episode": episode, "frames": None if episode is None else
                             100 * episode}}}


JOBS = [
    _job("ddpg", "random", 0, 0.90, 1000, 150, 30.0),
    _job("ddpg", "random", 1, 0.80, 1200, None, 50.0),
    _job("ddpg", "random", 2, 0.70, 1400, 250, 40.0),
    _job("naf", "random", 0, 0.95, 900, 80, 20.0),
    _job("naf", "fixed", 3, 1.00, 600, 40, 10.0),
    _job("ddpg", "fixed", 4, 0.00, None, None, 11.0)  # null: none reached the gate,
]


def _table_rows(text: str) -> dict[tuple[str, str], dict[str, str]]:
    lines = [line for line in text.splitlines() if line.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {}
    for line in lines[2:]:
        cells = dict(zip(header, (c.strip() for c in line.strip("|").split("|")), strict=True))
        rows[(cells["controller"], cells["init"])] = cells
    return rows


@pytest.fixture(scope="module")
def multirun(tmp_path_factory):
    return make_fake_multirun(tmp_path_factory.mktemp("sweep") / "multi", JOBS)


def test_one_row_per_algorithm_and_init_with_the_summaries_numbers(multirun):
    rows = _table_rows(report.build_report(multirun, baselines=False))
    assert list(rows) == [("ddpg", "fixed"), ("naf", "fixed"), ("ddpg", "random"),
                          ("naf", "random")]
    ddpg = rows[("ddpg", "random")]
    low = 0.8 - 4.303 * 0.1 / np.sqrt(3)  # t interval over 3 seeds, clipped at 1
    assert ddpg["success rate [95% CI]"] == f"0.800 [{low:.3f}, 1.000]"
    assert ddpg["steps to gate: mean (p95)"] == "1,200 (2,400)"
    assert ddpg["episodes to 90%"] == "200 (2/3 seeds)"
    assert ddpg["frames to 90%"] == "20,000 (2/3 seeds)"
    assert ddpg["wall time (s)"] == "40"
    assert ddpg["seeds"] == "0, 1, 2"
    assert ddpg["mean return"] == "10.0"
    assert "200 episodes" in ddpg["paper"]
    naf = rows[("naf", "random")]  # one seed: its own Wilson interval
    assert naf["success rate [95% CI]"] == "0.950 [0.900, 1.000]"
    assert naf["episodes to 90%"] == "80 (1/1 seeds)" and naf["seeds"] == "0"
    assert "100 episodes" in naf["paper"]
    never = rows[("ddpg", "fixed")]
    assert never["episodes to 90%"] == "not reached (0/1 seeds)"
    assert never["steps to gate: mean (p95)"] == "- (-)"


def test_cli_adds_baselines_and_writes_report_md(multirun, capsys):
    assert report.main([str(multirun), "--num-starts", "50"]) == 0
    printed = capsys.readouterr().out
    written = (multirun / "report.md").read_text()
    assert written.strip() in printed
    rows = _table_rows(written)
    for init in ("fixed", "random"):
        assert ("pursuit baseline", init) in rows and ("random baseline", init) in rows
    # The fake runs stop after 400 steps: pursuit from the fixed start cannot arrive in time,
    # while some random starts lie within 240 m of the gate.
    assert rows[("pursuit baseline", "fixed")]["success rate [95% CI]"].startswith("0.000")
    assert not rows[("pursuit baseline", "random")]["success rate [95% CI]"].startswith("0.000")
    assert "random: 50 random starts drawn with seed 12345" in written


def test_t_quantile():
    assert report.t_quantile95(1) == pytest.approx(12.706)
    assert report.t_quantile95(30) == pytest.approx(2.042, abs=2e-3)
    assert report.t_quantile95(1000) == pytest.approx(1.962, abs=1e-3)


def test_bad_inputs_give_clear_errors(tmp_path, capsys):
    assert report.main([str(tmp_path / "nothing")]) == 2
    assert "nothing: no such folder" in capsys.readouterr().err
    with pytest.raises(ValueError, match="not a multirun folder"):
        report.load_jobs(tmp_path)
    folder = make_fake_multirun(tmp_path / "multi", JOBS[:1])
    summary = folder / "0" / "summary.json"
    data = json.loads(summary.read_text())
    del data["wall_time_s"]
    summary.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"0/summary\.json: summary lacks the keys \['wall_t"):
        report.load_jobs(folder)
    summary.write_text('{\n  "algo": "ddpg",\n  oops\n}')
    with pytest.raises(ValueError, match=r"0/summary\.json:3: not valid JSON"):
        report.load_jobs(folder)


def test_seeds_that_agree_still_get_an_interval(tmp_path):
    """Two seeds at 0% have no spread; the pooled Wilson interval over their 2 x 100 episodes
    keeps the interval honest."""
    jobs = [_job("naf", "random", s, 0.0, None, None, 5.0) for s in (0, 1)]
    for job in jobs:
        job["summary"]["evaluation_episodes"] = 100
    rows = _table_rows(report.build_report(make_fake_multirun(tmp_path / "m", jobs),
                                           baselines=False))
    high = report.wilson_interval(0, 200)[1]
    assert rows[("naf", "random")]["success rate [95% CI]"] == f"0.000 [0.000, {high:.3f}]"
    assert high > 0.01


def test_unfinished_jobs_are_left_out_and_named(tmp_path):
    folder = make_fake_multirun(tmp_path / "m", JOBS[:2])
    (folder / "1" / "summary.json").unlink()  # still training
    text = report.build_report(folder, baselines=False)
    assert _table_rows(text)[("ddpg", "random")]["seeds"] == "0"
    assert "no summary.json yet: jobs 1." in text
