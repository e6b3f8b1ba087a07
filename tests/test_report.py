"""Report: one row per algorithm x init with the numbers of the summaries it read, beside the
baselines and the paper's claims; bad folders and summaries give clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_plots import make_fake_multirun

from shiprl.analysis import report


def _job(algo, init, seed, rate, steps, episode, wall, last=None):
    return {"algo": algo, "init": init, "seed": seed, "episodes": 5, "summary": {
        "success_rate": rate, "success_ci95": [rate - 0.05, min(1.0, rate + 0.05)],
        "mean_steps_to_gate": steps, "p95_steps_to_gate": steps and 2 * steps, "wall_time_s": wall,
        "mean_return": 10.0 * seed, "evaluation_episodes": 1 if init == "fixed" else 1000,
        "last": {"success_rate": rate if last is None else last},
        "first_validation_target": {
            "success": 0.97, "episode": episode,
            "frames": None if episode is None else 100 * episode,
            "wall_time_s": None if episode is None else wall / 2}}}


JOBS = [
    _job("ddpg", "random", 0, 0.90, 1000, 150, 30.0, last=0.5),
    _job("ddpg", "random", 1, 0.80, 1200, None, 50.0, last=0.6),
    _job("ddpg", "random", 2, 0.70, 1400, 250, 40.0, last=0.7),
    _job("naf", "random", 0, 0.95, 900, 80, 20.0),
    _job("naf", "fixed", 3, 1.00, 600, 40, 10.0),
    _job("naf", "fixed", 5, 1.00, 600, 40, 10.0),
    _job("naf", "fixed", 6, 0.00, None, None, 10.0),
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
    # Mean of the per-seed rates 0.9, 0.8, 0.7 with a t interval over 3 seeds: the 97.5%
    # quantile of t with 2 degrees of freedom is 4.303; standard error 0.1 / sqrt(3).
    half = 4.302653 * 0.1 / np.sqrt(3)
    assert ddpg["success [95% CI]"] == f"0.800 [{0.8 - half:.3f}, 1.000]"
    assert ddpg["per seed"] == "0.700-0.900"
    assert ddpg["last policy"] == "0.500-0.700"
    assert ddpg["steps to gate: mean (p95)"] == "1,200 (2,400)"
    assert ddpg["time to 97% (s)"] == "18 (2/3 seeds)"  # median of 15 and 20
    assert ddpg["frames to 97%"] == "20,000 (2/3 seeds)"
    assert ddpg["wall time (s)"] == "40"
    assert ddpg["seeds"] == "0, 1, 2"
    assert ddpg["mean return"] == "10.0"
    assert "200 episodes" in ddpg["paper"]
    naf = rows[("naf", "random")]  # one seed: the Wilson interval of 950 of 1000 episodes
    assert naf["success [95% CI]"] == "0.950 [0.935, 0.962]"
    assert naf["frames to 97%"] == "8,000 (1/1 seeds)" and naf["seeds"] == "0"
    assert "100 episodes" in naf["paper"]
    fixed = rows[("naf", "fixed")]  # 2 of 3 seeds passed: Wilson over the seeds
    assert fixed["success [95% CI]"] == "2/3 seeds [0.208, 0.939]"
    never = rows[("ddpg", "fixed")]
    assert never["success [95% CI]"] == "0/1 seeds [0.000, 0.793]"
    assert never["time to 97% (s)"] == "not reached (0/1 seeds)"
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
    assert rows[("pursuit baseline", "fixed")]["success [95% CI]"].startswith("0.000")
    assert not rows[("pursuit baseline", "random")]["success [95% CI]"].startswith("0.000")
    assert "random: 50 random starts drawn with seed 12345" in written
    # The title names the sweep folder, not the path of the machine it ran on.
    assert written.splitlines()[0] == "# Results: multi"


def test_t_interval_matches_the_textbook_value():
    mean, low, high = report.mean_ci95([0.9, 0.8, 0.7])
    assert mean == pytest.approx(0.8)
    assert high - mean == pytest.approx(4.302653 * 0.1 / np.sqrt(3), rel=1e-5)
    assert report.mean_ci95([0.5])[1] != report.mean_ci95([0.5])[1]  # NaN: one value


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


def test_unfinished_jobs_are_left_out_and_named(tmp_path):
    folder = make_fake_multirun(tmp_path / "m", JOBS[:2])
    (folder / "1" / "summary.json").unlink()  # still training
    text = report.build_report(folder, baselines=False)
    assert _table_rows(text)[("ddpg", "random")]["seeds"] == "0"
    assert "no summary.json yet: jobs 1." in text


def test_a_results_folder_may_gather_several_sweeps_and_find_a_job(tmp_path, capsys):
    folder = tmp_path / "results"
    make_fake_multirun(folder, JOBS[:3])
    make_fake_multirun(folder / "extra", JOBS[3:4])  # a later sweep, kept inside
    rows = _table_rows(report.build_report(folder, baselines=False))
    assert rows[("ddpg", "random")]["seeds"] == "0, 1, 2"
    assert rows[("naf", "random")]["seeds"] == "0"
    assert report.find_job(folder, "naf", "random", 0) == folder / "extra" / "0"
    assert report.main([str(folder), "--job", "ddpg", "random", "2"]) == 0
    assert capsys.readouterr().out.strip() == str(folder / "2")
    assert report.main([str(folder), "--job", "sac", "random", "0"]) == 2
    assert "no finished job with algo=sac" in capsys.readouterr().err


def test_jobs_of_other_tasks_get_rows_of_their_own():
    from shiprl.analysis.report import Job

    paper = Job(Path("a"), {"algo": "naf", "init": "random"})
    current = Job(Path("b"), {"algo": "naf", "init": "random",
                              "task": {"current_max_speed": 2.0, "course": "paper"}})
    slalom = Job(Path("c"), {"algo": "naf", "init": "random",
                             "task": {"current_max_speed": 0.0, "course": "slalom"}})
    assert paper.key == ("naf", "random")
    assert current.key == ("naf", "random, current 2 m/s")
    assert slalom.key == ("naf", "random, slalom")


def test_a_learner_on_a_prior_gets_a_row_apart_from_the_plain_learner():
    from shiprl.analysis.report import Job

    plain = Job(Path("a"), {"algo": "naf", "init": "random", "prior": "none"})
    older = Job(Path("b"), {"algo": "naf", "init": "random"})  # a summary from before priors
    residual = Job(Path("c"), {"algo": "naf", "init": "random", "prior": "cog_pursuit",
                               "task": {"current_max_speed": 2.0, "course": "paper"}})
    assert plain.key == older.key == ("naf", "random")
    assert residual.key == ("naf + cog_pursuit", "random, current 2 m/s")


def test_the_report_names_the_software_and_processor_of_each_group_of_jobs(tmp_path):
    avx2 = {"python": "3.11.7", "torch": "2.13.0+cpu", "torchrl": "0.15.0",
            "tensordict": "0.15.7", "numpy": "2.4.6", "gymnasium": "1.4.0",
            "hydra-core": "1.3.8", "machine": "x86_64", "cpu": "AMD EPYC",
            "cpu_capability": "AVX2", "cuda": None}
    avx512 = {**avx2, "cpu_capability": "AVX512", "cpu": "Intel Xeon"}
    jobs = [{**j, "summary": {**j["summary"], "provenance": p}}
            for j, p in zip(JOBS[:3], (avx2, avx512, avx2), strict=True)]
    folder = make_fake_multirun(tmp_path / "m", jobs + JOBS[3:4])  # the last one older
    text = report.build_report(folder, baselines=False)
    computed = text[text.index("Computed with: "):]
    assert ("x86_64 AMD EPYC (torch CPU kernels: AVX2) (jobs 0, 2)" in computed
            and "x86_64 Intel Xeon (torch CPU kernels: AVX512) (jobs 1)" in computed
            and "not recorded (older runs) (jobs 3)" in computed)
    assert "torch 2.13.0+cpu, torchrl 0.15.0, tensordict 0.15.7" in computed
    one = report.build_report(make_fake_multirun(tmp_path / "one", jobs[:1]), baselines=False)
    assert "Computed with: python 3.11.7, torch 2.13.0+cpu" in one and "(jobs" not in one
