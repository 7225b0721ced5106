"""Policy classes come from `policy._target_` (conf/policy/<name>.yaml); runs saved before `_target_`
was in the YAML resolve theirs through the option of their `name`."""

import inspect

import pytest

from vil.core.config import group_option, group_options
from vil.models.act import ACT
from vil.models.diffusion import DiffusionPolicy
from vil.models.policy_io import policy_class


@pytest.mark.parametrize("name", group_options("policy"))
def test_every_policy_option_names_its_class_and_states_its_architecture(name):
    p = group_option("policy", name)
    cls = policy_class(p)
    assert cls.name == name and cls.normalizer_mode in ("zscore", "minmax")
    params = list(inspect.signature(cls).parameters)
    assert params[:3] == ["encoder", "state_dim", "action_dim"]
    stated = [k for k in params[3:] if k in p]
    assert len(stated) >= 5, f"{name}: the YAML states only {stated} of its constructor's {params[3:]}"


def test_a_run_saved_without_target_resolves_the_same_class():
    assert policy_class({"name": "act"}) is ACT
    assert policy_class({"name": "diffusion"}) is DiffusionPolicy


def test_a_target_that_is_another_policy_is_refused():
    with pytest.raises(ValueError, match="_target_='vil.models.act.ACT' is 'act'"):
        policy_class({"_target_": "vil.models.act.ACT", "name": "diffusion"})


def test_an_unknown_policy_names_the_valid_ones():
    with pytest.raises(
        ValueError, match=r"unknown policy 'bc'; valid policy options: \['act', 'diffusion'\]"
    ):
        policy_class({"name": "bc"})
