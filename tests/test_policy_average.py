"""trainer.policy_average: the exponential moving average of the greedy policy's weights is
what a run validates, selects and exports, and training itself is untouched."""

from __future__ import annotations

import torch
from torch import nn

from shiprl.training.hooks import PolicyAverage
from tests.test_train_cli import (
    SELECTION,
    assert_same_result,
    best_row,
    read_rows,
    shiprl,
    train,
    validation_results,
    without_wall_time,
)

STATES = torch.tensor([[100.0, 200.0, 0.3, 0.01], [900.0, 500.0, -2.0, -0.1],
                       [500.0, 850.0, 1.5, 0.0], [20.0, 980.0, 3.0, 0.2]])


def _set(module: nn.Linear, weight: list, bias: list) -> None:
    with torch.no_grad():
        module.weight.copy_(torch.tensor(weight))
        module.bias.copy_(torch.tensor(bias))


def test_the_average_is_the_ema_of_the_weights_after_each_update():
    policy = nn.Linear(2, 1)
    average = PolicyAverage(policy, decay=0.75)
    _set(policy, [[1.0, 2.0]], [4.0])
    average()  # the first update takes the weights as they are
    _set(policy, [[3.0, -2.0]], [0.0])
    average()  # 0.75 * (1, 2, 4) + 0.25 * (3, -2, 0)
    _set(policy, [[-1.0, 6.0]], [8.0])
    average()  # 0.75 * (1.5, 1, 3) + 0.25 * (-1, 6, 8)
    torch.testing.assert_close(average.module.weight, torch.tensor([[0.875, 2.25]]))
    torch.testing.assert_close(average.module.bias, torch.tensor([4.25]))
    # the online policy keeps its own weights, and the average shares none of them
    torch.testing.assert_close(policy.weight, torch.tensor([[-1.0, 6.0]]))
    assert average.module.weight.data_ptr() != policy.weight.data_ptr()
    assert not any(p.requires_grad for p in average.module.parameters())


def test_a_checkpointed_average_continues_as_the_uninterrupted_one():
    policy = nn.Linear(2, 1)
    average = PolicyAverage(policy, decay=0.5)
    _set(policy, [[1.0, 1.0]], [1.0])
    average()
    _set(policy, [[3.0, 5.0]], [-1.0])
    average()
    restored = PolicyAverage(nn.Linear(2, 1), decay=0.5)
    restored.load_state_dict(average.state_dict())
    restored.policy = policy
    _set(policy, [[0.0, 0.0]], [2.0])
    average()
    restored()  # a restored average is past its first update: it averages, not copies
    torch.testing.assert_close(restored.module.weight, torch.tensor([[1.0, 1.5]]))
    torch.testing.assert_close(restored.module.bias, torch.tensor([1.0]))
    torch.testing.assert_close(restored.module.weight, average.module.weight)


def _actions(run_dir, name: str) -> torch.Tensor:
    return torch.jit.load(str(run_dir / name))(STATES)


def test_a_run_trains_the_same_and_validates_and_exports_the_average(tmp_path):
    online = train(tmp_path, "online", "algo=ddpg", *SELECTION)
    averaged = train(tmp_path, "averaged", "algo=ddpg", *SELECTION, "trainer.policy_average=0.9")
    # the collector explores with the online policy and the loss never reads the average
    assert read_rows(averaged / "episodes.csv") == read_rows(online / "episodes.csv")
    assert not torch.allclose(_actions(averaged, "policy_last.pt"),
                              _actions(online, "policy_last.pt"))
    # what was validated is what was exported: the rows are the exported policies' results
    rows = read_rows(averaged / "evaluations.csv")
    assert without_wall_time(averaged) != without_wall_time(online)
    assert_same_result(validation_results(averaged, "policy.pt"), best_row(rows))
    assert_same_result(validation_results(averaged, "policy_last.pt"), rows[-1])


def test_a_resumed_run_averages_as_the_uninterrupted_one(tmp_path):
    whole = train(tmp_path, "whole", "algo=ddpg", *SELECTION, "trainer.policy_average=0.9")
    part = train(tmp_path, "part", "algo=ddpg", *SELECTION, "trainer.policy_average=0.9",
                 "collector.total_frames=512")
    result = shiprl(str(part), "collector.total_frames=1024", cwd=tmp_path,
                    module="shiprl.resume")
    assert result.returncode == 0, result.stderr[-3000:]
    assert without_wall_time(part) == without_wall_time(whole)
    torch.testing.assert_close(_actions(part, "policy_last.pt"), _actions(whole, "policy_last.pt"),
                               rtol=0, atol=0)


def test_a_resume_that_changes_the_average_is_refused_in_one_line(tmp_path):
    run_dir = train(tmp_path, "run", "algo=ddpg", "collector.total_frames=256")
    before = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    result = shiprl(str(run_dir), "collector.total_frames=512", "trainer.policy_average=0.9",
                    cwd=tmp_path, module="shiprl.resume")
    assert result.returncode != 0
    assert ("trainer.policy_average=0.9 is invalid for a resume: expected the run's own 0.0"
            in result.stderr)
    assert "Traceback" not in result.stderr
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == before
