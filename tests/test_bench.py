"""The benchmark's pieces: the FLOP count and bound, the SB3 runner (present or not), the
compiled transition. No timing is asserted."""

from __future__ import annotations

import sys
import tempfile

import pytest
import torch

from shiprl.analysis import bench
from shiprl.envs import dynamics
from shiprl.training.compile import compiled_transition


def test_ddpg_update_flops_count_every_product_of_ddpgloss():
    gemms = bench.ddpg_update_gemms()
    # 5 forward passes of 3 layers, value backward (3 weights, 2 inputs), actor backward
    # through the critic (2 inputs) and the actor (3 weights, 2 inputs)
    assert len(gemms) == 15 + 5 + 2 + 5
    flops = sum(2 * m * k * n for _, m, k, n in gemms)
    assert flops == 461_824_000
    assert ("fwd", 256, 401, 300) in gemms and ("dw", 300, 256, 401) in gemms


def test_the_bound_runner_makes_exactly_the_listed_products_in_order(monkeypatch):
    gemms = [("fwd", 8, 4, 3), ("dx", 8, 3, 4), ("dw", 3, 8, 4), ("fwd", 8, 4, 3)]
    assert bench.gemm_flops(gemms) == 4 * 2 * 8 * 4 * 3
    run = bench.gemm_runner(gemms, updates=2)
    calls = []
    real_addmm, real_mm = torch.addmm, torch.mm

    def addmm(b, x, w):
        calls.append(("fwd", *x.shape, w.shape[1]))
        return real_addmm(b, x, w)

    def mm(a, b):
        calls.append(("mm", *a.shape, b.shape[1]))
        return real_mm(a, b)

    monkeypatch.setattr(torch, "addmm", addmm)
    monkeypatch.setattr(torch, "mm", mm)
    assert run() == 2
    # (m, k, n) of y[m, n] = x[m, k] W[k, n] for each kind, twice over: dx = dy[8, 3] W[3, 4],
    # dw = dy^T[3, 8] x[8, 4]
    once = [("fwd", 8, 4, 3), ("mm", 8, 3, 4), ("mm", 3, 8, 4), ("fwd", 8, 4, 3)]
    assert calls == once * 2
    with pytest.raises(ValueError, match="kind='bmm' is invalid"):
        bench.gemm_op("bmm", 2, 2, 2)


def test_the_optim_table_divides_rates_of_the_same_round_robin(monkeypatch, capsys):
    # The runners replaced by stand-ins and the timing by fixed rates: the table must divide
    # the pipeline's rate by the bound row's rate of the same median_rates call, and give the
    # bound's sgemm rate as that rate times the update's FLOPs.
    fake = {"DDPG (pipeline)": 90.0, bench.BOUND: 120.0, "SB3 DDPG": 60.0,
            "DDPG (pipeline, prioritised replay)": 81.0}
    for name in ("pipeline_update_runner", "eager_update_runner", "sb3_update_runner",
                 "plain_ddpg_runner", "prioritized_update_runner"):
        monkeypatch.setattr(bench, name, lambda *a, **k: (lambda: 1))
    calls = []

    def median_rates(runners, repeats):
        assert bench.BOUND in runners  # timed in the same round-robin as the updates
        calls.append(torch.get_num_threads())
        return {name: fake.get(name, 1.0) for name in runners}

    monkeypatch.setattr(bench, "median_rates", median_rates)
    bench.optim_section(bench.parse_args(["--optim-threads", "1", "--repeats", "1"]))
    rows = {line.split("|")[1].strip(): line.split("|")[2].strip()
            for line in capsys.readouterr().out.splitlines() if line.startswith("|")}
    assert calls == [1]
    assert rows["DDPG pipeline / FLOP bound"] == "75%"
    assert rows["DDPG pipeline / SB3 DDPG"] == "1.50"
    assert rows["DDPG prioritised / uniform replay"] == "0.90"
    assert rows["sgemm GFLOP/s (the bound's 462 MFLOP per update)"] == "55.4"  # 120 x 461.8M


def test_the_train_table_runs_the_thread_counts_round_robin_and_divides_them(monkeypatch,
                                                                            capsys):
    # The short runs replaced by fixed rates: every repeat runs every learner at every thread
    # count in turn, the table shows the medians and the last count's frames/s over the first.
    order = []
    fps = {1: [100.0, 300.0, 200.0], 2: [150.0, 350.0, 400.0]}  # medians 200 and 350

    def train_once(algo, threads):
        order.append((algo, threads))
        return fps[threads][sum(1 for a, t in order if (a, t) == (algo, threads)) - 1], 1.0

    monkeypatch.setattr(bench, "_train_once", train_once)
    bench.train_section(bench.parse_args(["--train-threads", "1,2", "--repeats", "3"]))
    algos = ["ddpg", "naf", "td3", "sac"]
    assert order == [(a, t) for _ in range(3) for a in algos for t in (1, 2)]
    rows = [[c.strip() for c in line.split("|")[1:-1]]
            for line in capsys.readouterr().out.splitlines() if line.startswith("|")]
    assert rows[0][-1] == "2 / 1 thr."
    assert [r[0] for r in rows[2:]] == algos
    for row in rows[2:]:
        assert row[1] == "200" and row[3] == "350" and row[-1] == "1.75"


def test_sb3_runner_is_none_without_stable_baselines3(monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import raises ImportError
    assert bench.sb3_update_runner("ddpg", 1) is None
    assert "pip install .[bench]" in bench.SB3_MISSING


@pytest.mark.parametrize("kind", ["ddpg", "td3", "sac"])
def test_sb3_runner_trains_on_a_filled_buffer_and_leaves_no_log_folder(kind, tmp_path,
                                                                       monkeypatch):
    pytest.importorskip("stable_baselines3")
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # where SB3's default logger writes
    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    run = bench.sb3_update_runner(kind, 2, batch=32, size=512)
    assert run() == 2
    assert tempfile.gettempdir() == str(tmp_path)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_compiled_transition_gives_the_eager_step():
    params = dynamics.ShipParams()
    g = torch.Generator().manual_seed(0)
    state = torch.rand(4096, 4, generator=g) * torch.tensor([1000, 1000, 6.28, 0.5])
    state[:, 2] -= 3.14
    state[:, 3] -= 0.25
    action = (torch.rand(4096, 1, generator=g) * 2 - 1) * 0.3
    eager = dynamics.transition(state, action, params)
    compiled = compiled_transition()(state, action, params)
    assert compiled.gate_passed.dtype == compiled.out_of_bounds.dtype == torch.bool
    for got, want in zip(compiled, eager, strict=True):
        if want is None:
            assert got is None
        else:
            torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-4)


def test_the_env_loops_take_their_actions_from_the_pool_in_turn():
    from torchrl.collectors import Collector

    params = dynamics.ShipParams()
    pool = bench.ActionPool(8, params, seed=3)
    first = [pool() for _ in range(bench.ActionPool.SIZE)]
    assert all(a.shape == (8, 1) for a in first)
    assert all(bool((a.abs() <= params.max_rate).all()) for a in first)
    assert not torch.equal(first[0], first[1])  # distinct draws
    assert pool() is first[0]  # then the same tensors again, in turn
    pool = bench.ActionPool(8, params, seed=3)
    collector = Collector(bench._env(8), policy=bench.pool_policy(pool), trust_policy=True,
                          frames_per_batch=8 * 6, total_frames=8 * 6)
    batch = next(iter(collector))
    collector.shutdown()
    # the Collector calls its policy once when built: the batch starts wherever that left it
    size = bench.ActionPool.SIZE
    start = [k for k in range(size) if torch.equal(batch["action"][:, 0], pool.actions[k])]
    assert len(start) == 1
    expected = torch.stack([pool.actions[(start[0] + t) % size] for t in range(6)], 1)
    assert torch.equal(batch["action"], expected)  # [8 ships, 6 steps, 1]
    assert bench.rollout_runner(8, 5)() == 40 and bench.step_runner(8, 5)() == 40
