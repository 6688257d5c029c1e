"""Fixed-seed records against records written by earlier code: refactors must leave them unchanged.

``tests/data/learner_records/<method>/{episodes,agents,slots}.csv`` were written by the learners as of
commit b799e43 (before the issue-8/16 restructuring of ``reprolib.learners``) with the call in
:func:`_run`. Later changes that alter what is computed are switched back to the old reading here
(:data:`LEGACY`; each switch has its erratum), so the comparison isolates pure refactors. Methods a bug
fix changed without a switch (:data:`CHANGED_BY_FIX`) are not compared.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import torch

from reprolib.learners.methods import METHODS
from reprolib.learners.toy import SwarmEnv
from reprolib.learners.train import train

DATA = Path(__file__).resolve().parent / "data" / "learner_records"

#: Method overrides that restore the computation of the fixture's code.
LEGACY: dict = {"ppo__mixed_minibatches": "all-real-rows",   # paper/errata/learner-mixed-minibatch-steps.toml
                "net__reward_stats": "after-update",          # paper/errata/learner-reward-statistics.toml
                "ppo__chunk_len": 1,                          # paper/errata/learner-recurrent-training.toml (default)
                "ppo__clip_groups": "agent",                  # paper/errata/learner-gradient-clip-groups.toml
                "rollout__bootstrap_branch_end": False,       # paper/errata/learner-branch-end.toml
                # the fixture's code took ModelConfig.steps fits per iteration; now per episode, and
                # _run's iterations hold 2 episodes: half the smoke profile's 10 gives the same 10 fits
                "model__steps": 5}                            # paper/errata/learner-parallel-episodes.toml

#: Methods whose records a bug fix changed (no switch restores a bug).
CHANGED_BY_FIX: dict[str, str] = {
    "cppo-mb": "the centralised model's minibatches join one environment step for all agents (issue 16, bug 1)"}


def _swarm():
    return SwarmEnv(num_agents=3, kappa=2, horizon=8)


def _run(method: str, out: Path):
    torch.set_num_threads(1)
    return train(method, _swarm, profile="smoke", seed=0, episodes=6, profile_overrides={"num_envs": 2},
                 method_overrides=LEGACY, out=out)


@pytest.mark.parametrize("method", [m for m in METHODS if m not in CHANGED_BY_FIX])
def test_records_equal_those_of_the_earlier_code(method, tmp_path):
    _run(method, tmp_path)
    for name in ("episodes", "agents", "slots"):
        new, old = pd.read_csv(tmp_path / f"{name}.csv"), pd.read_csv(DATA / method / f"{name}.csv")
        assert list(new.columns) == list(old.columns), name
        # byte-identical on the machine that wrote them; a tolerance for another CPU's float kernels
        pd.testing.assert_frame_equal(new, old, check_exact=False, rtol=1e-6, atol=1e-9, obj=f"{method}/{name}")


def test_fixture_covers_every_method():
    assert set(CHANGED_BY_FIX) <= set(METHODS)
    assert {p.name for p in DATA.iterdir()} == set(METHODS)
