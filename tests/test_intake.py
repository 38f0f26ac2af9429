"""The tick's command budget (sim_host/intake.py): how many waiting commands it looks at, and whose."""

from __future__ import annotations

import pytest

from sim_host import intake


@pytest.mark.parametrize(
    ("waiting", "allowed", "shares"),
    [
        ((3, 1), 10, (3, 1)),  # both fit: all of both
        ((0, 0), 2, (0, 0)),
        ((500, 0), 10, (10, 0)),  # a flood on one key, nothing on the other: all to the flood
        ((500, 2), 10, (8, 2)),  # the quiet key gets all it waits for
        ((3, 500), 10, (3, 7)),
        ((500, 500), 10, (5, 5)),  # two floods: half each
        ((500, 500), 3, (2, 1)),
        ((500, 500), 2, (1, 1)),
    ],
)
def test_shares_give_a_quiet_key_all_it_waits_for_and_split_two_floods(
    waiting: tuple[int, int], allowed: int, shares: tuple[int, int]
) -> None:
    assert intake.shares(waiting, allowed) == shares
    assert sum(shares) <= allowed


def test_the_budget_pays_for_commands_at_their_cost_and_at_least_one_of_each_key() -> None:
    assert intake.allowed(0.5e-3, 50e-6) == 10
    assert intake.allowed(0.5e-3, 1.0) == intake.MIN_ALLOWED == 2
    assert intake.allowed(0.5e-3, 0.0) == 500  # an estimate never below MIN_COST_S


def test_the_cost_estimate_moves_towards_each_ticks_measure_and_ignores_ticks_that_checked_none() -> None:
    cost = intake.INITIAL_COST_S
    assert intake.learned_cost(cost, 1.0, 0) == cost
    for _ in range(100):
        cost = intake.learned_cost(cost, 20 * 10e-6, 20)
    assert cost == pytest.approx(10e-6, rel=1e-3)
    assert intake.learned_cost(cost, 0.0, 5) >= intake.MIN_COST_S
