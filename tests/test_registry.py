"""The one method registry and the one profile table: every consumer agrees with them."""
import dataclasses

import pytest

from reprolib import figures, methods, paper, profiles
from reprolib.learners import methods as learner_methods
from reprolib.validation import ConfigError


def test_registry_and_learner_configs_name_the_same_methods():
    learned = {m.id for m in methods.METHODS.values()
               if m.learned and m.implemented and m.runner == methods.Method.runner}
    assert learned == set(learner_methods.METHODS)
    for mid in learned:
        cfg = methods.learner_config(mid)
        assert cfg.name == mid
        assert cfg.model_based == (methods.get(mid).setting == "model-based")


def test_the_papers_method_has_exactly_one_id():
    proposed = [m.id for m in methods.METHODS.values() if m.role == "proposed"]
    assert proposed == ["ours-mb"]
    assert "ours" not in methods.METHODS and "full" not in methods.METHODS
    claims = paper.load_claims()
    used = {v["method"] for v in claims["values"]}
    assert "ours-mb" in used and used <= set(methods.METHODS)


def test_unknown_or_untrainable_method_is_a_clear_error():
    with pytest.raises(ConfigError, match="method = 'nope' is invalid: must be one of .*ours-mb"):
        methods.get("nope")
    with pytest.raises(ConfigError, match="'sca' is invalid: it is not a learned method"):
        methods.learner_config("sca")
    with pytest.raises(ConfigError, match="'matd3' is invalid: .*own runner reprolib.competitors.matd3:train"):
        methods.learner_config("matd3")


def test_figures_read_labels_and_colours_from_the_registry():
    for m in methods.METHODS.values():
        assert figures.METHOD_LABELS[m.id] == m.label and figures.METHOD_COLORS[m.id] == m.color
    # twins share the family colour, different families do not
    assert figures.METHOD_COLORS["cppo"] == figures.METHOD_COLORS["cppo-mb"]
    fam = {m.family: m.color for m in methods.METHODS.values() if m.role in ("proposed", "baseline", "sota")}
    assert len(set(fam.values())) == len(fam)


def test_profile_table_is_the_one_source():
    assert profiles.PROFILE_NAMES == ("smoke", "quick", "paper")
    p = profiles.get_profile("paper")
    assert p.episodes == 2000 and p.num_envs == profiles.PAPER_NUM_ENVS
    assert set(p.training()) == set(profiles.TRAINING_FIELDS)
    # every profile defines the same notebook sample sizes, growing from smoke to paper
    keys = [set(profiles.get_profile(n).samples) for n in profiles.PROFILE_NAMES]
    assert keys[0] == keys[1] == keys[2]
    for name in ("channel_scalar_draws", "offloading_draws", "algorithm_episodes"):
        sizes = [profiles.get_profile(n).sample(name) for n in profiles.PROFILE_NAMES]
        assert sizes == sorted(sizes) and sizes[0] < sizes[-1]
    with pytest.raises(KeyError, match="no sample size 'nope'; known: .*theory"):
        p.sample("nope")
    with pytest.raises(ConfigError, match="profile='full'; allowed: smoke, quick, paper"):
        profiles.get_profile("full")


@pytest.mark.parametrize("field, value, allowed", [
    ("episodes", 0, "must be an integer >= 1"),
    ("num_envs", 2.5, "must be an integer >= 1"),
    ("num_envs", True, "must be an integer >= 1"),
    ("cell_timeout", -1.0, "a number of seconds > 0"),
])
def test_profile_validation_names_field_value_and_range(field, value, allowed):
    with pytest.raises(ConfigError, match=rf"Profile.{field} = {value!r} is invalid: {allowed}"
                       if field != "cell_timeout" else allowed):
        dataclasses.replace(profiles.get_profile("smoke"), **{field: value})


def test_one_error_type_for_every_config():
    from reprolib import Scenario, ScenarioError
    from reprolib.env.options import EnvOptionError, EnvOptions
    from reprolib.learners.config import PPOConfig

    for make, err in ((lambda: Scenario.paper().replace(num_uavs=0), ScenarioError),
                      (lambda: EnvOptions(kappa=-1), EnvOptionError),
                      (lambda: PPOConfig(clip=2.0), ConfigError)):
        with pytest.raises(ConfigError, match=r" = .* is invalid: ") as info:
            make()
        assert isinstance(info.value, err)


def test_reprolib_train_runs_through_the_registry(monkeypatch):
    import reprolib

    assert reprolib.train is methods.run
    seen = {}
    monkeypatch.setattr("reprolib.learners.train.train", lambda mid, **kw: seen.update(mid=mid, **kw) or "records")
    assert methods.run("dppo", seed=3) == "records" and seen == {"mid": "dppo", "seed": 3}
    pending = dataclasses.replace(methods.get("matd3"), id="pending", implemented=False)
    monkeypatch.setitem(methods.METHODS, "pending", pending)
    with pytest.raises(ConfigError, match="'pending' is invalid: it is not implemented yet"):
        methods.run("pending")


def test_scenario_presets():
    from reprolib import Scenario, ScenarioError
    from reprolib.scenario import PRESETS

    assert Scenario.preset("paper") == Scenario.paper() and "paper" in PRESETS
    with pytest.raises(ScenarioError, match="scenario = 'nope' is invalid: must be one of paper"):
        Scenario.preset("nope")
