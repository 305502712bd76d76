"""Implement-it exercises: every worked solution passes its check, and typical mistakes are
caught and named (the mask, the clipping, the gradient, the shape) without the package's
values being shown."""
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import teacher_solutions

from mgtr_ref.implement import TASKS, check_code, stub_of, verdict

ROOT = Path(__file__).resolve().parents[1]


SOLUTIONS = teacher_solutions()


def test_every_task_has_a_solution_and_a_notebook_that_checks_it():
    assert set(SOLUTIONS.IMPLEMENTATIONS) == set(TASKS) and len(TASKS) >= 12
    for task in TASKS:
        notebook = next((ROOT / "notebooks").glob(f"{task.split('.')[0]}_*.py"))
        assert f'check_code("{task}"' in notebook.read_text(), f"{notebook.name}: no {task}"


@pytest.mark.parametrize("task", sorted(TASKS))
def test_the_solution_is_right(task, capsys):
    assert check_code(task, SOLUTIONS.IMPLEMENTATIONS[task]), capsys.readouterr().out
    assert capsys.readouterr().out.startswith(f"{task}: right (")


def test_an_unwritten_stub_is_told_to_be_written():
    namespace = {}
    exec(stub_of("03.i1"), namespace)                    # the stub as a notebook shows it
    right, message = verdict("03.i1", namespace["masked_max"])
    assert not right and message.endswith("returned None: write the function's body")

    def raises(x, mask):
        raise NotImplementedError
    assert "not written yet" in verdict("03.i1", raises)[1]
    assert verdict("03.i1", 3)[1] == "03.i1: pass the function itself, not 3"
    with pytest.raises(KeyError, match="no implement-it exercise '99.i9'"):
        check_code("99.i9", raises)


def test_a_forgotten_mask_is_named_and_the_right_cases_said():
    right, message = verdict("03.i1", lambda x, mask: x.amax(-2))
    assert not right
    assert message.startswith("03.i1: not yet. With some points masked: ")
    assert "values differ" in message and "(Right with every point valid" in message
    softmax = verdict("07.i1", lambda s, valid: torch.softmax(s, -1))[1]
    assert "With some keys masked" in softmax


def test_missing_clipping_fails_only_beyond_the_range():
    def unclipped(params, target, mask):         # the right NLL, without the clipping
        ls, rho = params[..., 2:4], params[..., 4].clamp(-0.99, 0.99)
        z = (target - params[..., :2]) / ls.exp()
        q = (z[..., 0] ** 2 + z[..., 1] ** 2 - 2 * rho * z[..., 0] * z[..., 1]) / (1 - rho ** 2)
        nll = np.log(2 * np.pi) + ls.sum(-1) + 0.5 * (1 - rho ** 2).log() + 0.5 * q
        return (nll * mask).sum(-1)
    right, message = verdict("09.i1", unclipped)
    assert not right and "With parameters beyond the clipping range" in message
    assert "Right with parameters within the clipping range; some steps masked" in message


def test_a_broken_gradient_is_caught_though_the_values_are_right():
    def detached(x, mask):
        return SOLUTIONS.masked_max(x.detach(), mask)
    assert "no gradient flows back" in verdict("03.i1", detached)[1]

    def straight_through(scores, valid):   # right values, the wrong gradient
        right = SOLUTIONS.masked_softmax(scores, valid)
        return right.detach() + scores - scores.detach()
    assert "the gradient of argument 0" in verdict("07.i1", straight_through)[1]


def test_shapes_and_kinds_are_reported():
    keepdim = verdict("03.i1", lambda x, mask: SOLUTIONS.masked_max(x, mask)[..., None, :])[1]
    assert "shape (3, 1, 5) where (3, 5) is expected" in keepdim
    as_array = verdict("03.i1", lambda x, mask: SOLUTIONS.masked_max(x, mask).detach().numpy())
    assert "returns an array where a tensor is expected" in as_array[1]
    last_step = verdict("09.i2", lambda g, f, m: ((g - f[:, -1, None, :2]) ** 2).sum(-1)
                        .argmin(1))[1]
    assert "With the last steps not valid" in last_step


def test_messages_never_show_the_packages_values():
    """A wrong answer's message holds counts and the largest difference, not the values."""
    right, message = verdict("10.i1", lambda c, t, n: 0.123456)
    assert not right and "1 of 1 values differ" in message
    expected = SOLUTIONS.average_precision(*TASKS["10.i1"].cases(np.random.default_rng(0))[0]
                                           .args)
    assert f"{expected:.3g}" not in message.replace("0.123456", "")
