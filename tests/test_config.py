"""The config home: option names from the dataclass fields, type checks at construction."""

import dataclasses

import pytest

import swarm_env as se
from swarm_env.config import SensorNoise, make_task, option_names
from swarm_env.params import MAX_ROBOTS, OptionTypeError


def test_option_names_are_the_dataclass_fields():
    names = set(option_names())
    for cls in (se.SwarmParams, se.SimParams, SensorNoise):
        assert {f.name for f in dataclasses.fields(cls)} <= names
    assert {"scenario", "action_level", "episode_seconds", "randomize", "reward"} <= names
    # every name is accepted by make_task (with a value of its kind) and nothing else is
    with pytest.raises(TypeError, match="unknown option"):
        make_task(colour="red")


@pytest.mark.parametrize("kwargs, name", [
    ({"range_noise": "1e-2"}, "range_noise"),  # what PyYAML gives for 1e-2
    ({"control_period": True}, "control_period"),
    ({"reward": {"w_speed": "1"}}, "w_speed"),
    ({"dt": [0.005]}, "dt"),
    ({"delta": "1.5"}, "delta"),
    ({"n_robots": 21.0}, "n_robots"),
    ({"n_robots": True}, "n_robots"),
    ({"k_nearest": 6.0}, "k_nearest"),
    ({"max_cycles": "100"}, "max_cycles"),
    ({"episode_seconds": "30"}, "episode_seconds"),
    ({"randomize": {"mass": "0.3"}}, "mass"),
    ({"randomize": {"friction": ("0.5", 2.0)}}, "friction"),
    ({"dpd": {"k_dp": None}}, "k_dp"),
    ({"allow_any_range": 1}, "allow_any_range"),
    ({"dropout": False}, "dropout"),
    ({"randomize": [0.3]}, "randomize"),
    ({"robot": {"r": 0.1}}, "robot"),
])
def test_wrong_types_raise_at_construction_naming_the_option(kwargs, name):
    with pytest.raises(OptionTypeError, match=name) as info:
        make_task(**kwargs)
    assert isinstance(info.value, TypeError) and isinstance(info.value, ValueError)
    with pytest.raises(TypeError, match=name):
        se.parallel_env(**kwargs)


@pytest.mark.parametrize("kwargs, name, allowed", [
    ({"dt": 1e-5}, "dt", "[0.0001, 0.01]"),
    ({"n_robots": MAX_ROBOTS + 1}, "n_robots", "100000"),
    ({"action_level": "force"}, "action_level", "torque"),
    ({"scenario": "flocking"}, "scenario", "formation"),
    ({"sensing_method": "kdtree"}, "sensing_method", "grid"),
    ({"k_nearest": 65}, "k_nearest", "64"),
    ({"episode_seconds": -1.0}, "episode_seconds", "allowed"),
])
def test_out_of_range_options_name_the_allowed_range(kwargs, name, allowed):
    with pytest.raises(ValueError, match=name) as info:
        make_task(**kwargs)
    assert allowed in str(info.value)


def test_too_large_dt_reports_the_worst_randomisation_corner():
    # nominal robot at dt = 0.005 is stable; a light, strongly-driven corner is not
    with pytest.raises(ValueError, match="too large") as info:
        make_task(randomize={"mass": (0.3, 1.0), "motor": (1.0, 2.0)})
    msg = str(info.value)
    assert "corner" in msg and "'mass': 0.3" in msg and "'motor': 2.0" in msg


def test_n_robots_beyond_the_maximum_is_refused_before_agents_are_named():
    with pytest.raises(ValueError, match="n_robots"):
        se.parallel_env(n_robots=10**9)  # would build a billion names if checked late
