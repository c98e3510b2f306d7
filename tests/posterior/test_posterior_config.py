"""The update's configs: each rejects bad values, the tree switches steps off with None only, observation models
and dotted settings."""

from __future__ import annotations

import pytest

from eos_pomdp.errors import ConfigError
from eos_pomdp.posterior import (OBSERVATIONS, CoherenceConfig, CoMotionConfig, CoverageConfig, ForgetConfig,
                                 FreshConfig, FuseConfig, JoinConfig, LikelihoodStepConfig, MergeConfig,
                                 PerceiveConfig, RefreshConfig, RegisterConfig, RevealConfig, SplitConfig,
                                 UpdateConfig)
from eos_pomdp.tracking import LikelihoodConfig

BAD = [
    (RegisterConfig, {"seen_tolerance": 0.0}), (RegisterConfig, {"min_displacement": -0.001}),
    (RegisterConfig, {"registration": 0.003}),
    (CoMotionConfig, {"tolerance": 0.0}), (CoMotionConfig, {"min_move": -0.01}), (CoMotionConfig, {"cross": -0.1}),
    (SplitConfig, {"odds": 0.0}), (SplitConfig, {"below": 1.5}), (SplitConfig, {"gain": -1.5}),
    (SplitConfig, {"known_iou": 0.0}),
    (JoinConfig, {"odds": 0.0}), (JoinConfig, {"convexity": 1.5}),
    (FuseConfig, {"voxel": 0.0}), (FuseConfig, {"rigid_score": 2.0}),
    (CoherenceConfig, {"rigid_gain": -1.0}), (CoherenceConfig, {"separation_gain": -1.0}),
    (CoherenceConfig, {"separation_gap": 0.0}), (CoherenceConfig, {"separation_share": 1.5}),
    (LikelihoodStepConfig, {"pool": "mean"}), (LikelihoodStepConfig, {"change": 0.0}),
    (PerceiveConfig, {"foreground_height": 0.0}),
    (RefreshConfig, {"iou": 0.5}), (RefreshConfig, {"cover": 0.0}), (RefreshConfig, {"cover": 1.5}),
    (RefreshConfig, {"overlap": -0.1}),
    (MergeConfig, {"iou": 0.5}),
    (FreshConfig, {"gain": 0.0}), (FreshConfig, {"gain": -1.0}), (FreshConfig, {"floor": 0.0}),
    (FreshConfig, {"iou": 1.5}),
    (CoverageConfig, {"cost": 0.0}), (CoverageConfig, {"tolerance": -0.1}),
    (ForgetConfig, {"score": 0.0}), (ForgetConfig, {"foreground": 1.5}), (ForgetConfig, {"colour": 0.0}),
    (RevealConfig, {"overlap": 1.5}), (RevealConfig, {"margin_px": -1}),
    (UpdateConfig, {"split": 0.3}), (UpdateConfig, {"register": None}), (UpdateConfig, {"seed": 0.5}),
]


@pytest.mark.parametrize("cls, bad", BAD, ids=[f"{c.__name__}-{next(iter(b))}" for c, b in BAD])
def test_configs_reject_bad_values(cls, bad):
    with pytest.raises(ConfigError):
        cls(**bad)


def test_the_default_configs_are_valid_and_switch_steps_off_with_none_only():
    config = UpdateConfig()
    assert config.likelihood is None and config.observation == "rigidity" and not config.uses_likelihood
    off = UpdateConfig(split=None, join=None, wholeness=None, coherence=None, refresh=None, merge=None, fresh=None,
                       coverage=None, forget=None, reveal=None)
    assert off.observation == "none"
    for required in ("register", "comotion", "fuse", "perceive"):
        with pytest.raises(ConfigError, match=required):
            UpdateConfig(**{required: None})


def test_observation_models_choose_the_steps_that_read_the_push():
    assert OBSERVATIONS == ("rigidity", "likelihood", "both")
    for name in OBSERVATIONS:
        assert UpdateConfig.for_observation(name).observation == name
    likelihood = UpdateConfig.for_observation("likelihood")
    assert likelihood.wholeness is None and likelihood.coherence is None and likelihood.uses_likelihood
    assert UpdateConfig.for_observation("rigidity") == UpdateConfig()
    assert UpdateConfig.for_observation("both", seed=3).seed == 3
    with pytest.raises(ConfigError, match="observation"):
        UpdateConfig.for_observation("magic")


def test_dotted_settings_replace_fields_switch_steps_on_and_off_and_validate():
    config = UpdateConfig().with_settings({"split.odds": 0.5, "join": None, "likelihood": {},
                                           "likelihood.depth.temperature": 0.2, "register.registration.seed": 3})
    assert config.split.odds == 0.5 and config.join is None and config.register.registration.seed == 3
    assert config.likelihood == LikelihoodStepConfig(depth=LikelihoodConfig(temperature=0.2))
    assert config.coherence == UpdateConfig().coherence  # the rest is untouched
    assert UpdateConfig().with_settings({"forget": {"colour": None}}).forget == ForgetConfig(colour=None)
    for bad, match in [({"split.nothing": 1}, "no field"), ({"nothing": 1}, "no field"),
                       ({"likelihood.pool": "min"}, "switch it on"), ({"split.odds": -1.0}, "odds"),
                       ({"seed": {}}, "not a config"), ({"likelihood": {"nothing": 1}}, "nothing")]:
        with pytest.raises(ConfigError, match=match):
            UpdateConfig().with_settings(bad)
