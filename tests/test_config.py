"""The config home: option names from the dataclass fields, type checks at construction."""

import dataclasses
import inspect
import math
from pathlib import Path

import numpy as np
import pytest

import swarm_env as se
from swarm_env.config import Randomization, RewardParams, SensorNoise, make_task, option_names
from swarm_env.params import MAX_ROBOTS, OptionTypeError

ROOT = Path(__file__).resolve().parents[1]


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


# ------------------------------------------------------------------ every option's type
def _annotations() -> dict[str, str]:
    """The declared type of every option of make_task, as written in the source."""
    from swarm_env.config import ScenarioParams

    out = {name: p.annotation for name, p in inspect.signature(make_task).parameters.items()
           if p.kind is inspect.Parameter.KEYWORD_ONLY}
    for cls in (se.SwarmParams, se.SimParams, SensorNoise, se.PhysicsParams, ScenarioParams):
        out.update({f.name: f.type for f in dataclasses.fields(cls)})
    return out


def _wrong_values(annotation: str) -> list:
    """Values of a wrong type for an option declared ``annotation`` (None where None is not
    allowed; a bool, a string, a sequence where a number belongs; a number where a
    sequence, a string or a bool belongs)."""
    base = annotation.replace(" | None", "")
    if base == "float | tuple[float, float]":  # a fraction or a (lo, hi) pair
        base = "fraction"
    values = {
        "fraction": ["0.3", True],
        "bool": [1, 0.0, "True"],
        "int": [1.5, "3", True],
        "float": ["1.0", True, [1.0]],
        "str": [1, True, ["formation"]],
        "Any": ["x", 1.0, [0.3]],
        "RobotParams": ["x", 1.0, {"r": 0.1}],
    }.get(base)
    if base.startswith("tuple["):
        values = [1.0, "x", True]
    assert values is not None, f"no wrong values for the annotation {annotation!r}: extend the table"
    if "None" not in annotation and base != "Any":
        values.append(None)
    return values


WRONG_TYPES = [(name, value) for name, ann in sorted(_annotations().items())
               if name in option_names() for value in _wrong_values(ann)]


def test_the_type_table_covers_every_option():
    assert {name for name, _ in WRONG_TYPES} == set(option_names())


@pytest.mark.parametrize("name, value", WRONG_TYPES, ids=[f"{n}={v!r}" for n, v in WRONG_TYPES])
def test_every_option_refuses_a_wrong_type_naming_the_option_and_the_value(name, value):
    with pytest.raises(OptionTypeError) as info:
        make_task(**{name: value})
    msg = str(info.value)
    assert name in msg and repr(value) in msg and "is not a" in msg, msg
    assert isinstance(info.value, TypeError) and isinstance(info.value, ValueError)


#: the options given as a dict of a dataclass's fields, and that dataclass
NESTED = {"dpd": se.DPDParams, "pd": se.PDParams, "reward": RewardParams, "randomize": Randomization}
NESTED_WRONG = [(option, f.name, value) for option, cls in NESTED.items() for f in dataclasses.fields(cls)
                for value in _wrong_values(f.type)]


@pytest.mark.parametrize("option, name, value", NESTED_WRONG,
                         ids=[f"{o}.{n}={v!r}" for o, n, v in NESTED_WRONG])
def test_every_field_of_a_dict_option_refuses_a_wrong_type(option, name, value):
    with pytest.raises(OptionTypeError) as info:
        make_task(**{option: {name: value}})
    msg = str(info.value)
    assert name in msg and repr(value) in msg and "is not a" in msg, msg


@pytest.mark.parametrize("name, value", [("motor", "x"), ("r", "0.025"), ("wheel_load_fraction", True)])
def test_the_robot_refuses_a_wrong_type_naming_the_field(name, value):
    with pytest.raises(OptionTypeError, match=f"RobotParams.{name} = {value!r}"):
        se.RobotParams(**{name: value})


def test_goal_hold_of_the_wrong_type_is_refused():
    # the two cases: a bool passed, None gave a bare TypeError from a comparison
    for value in (True, None):
        with pytest.raises(OptionTypeError, match="ScenarioParams.goal_hold"):
            make_task(scenario="obstacles", goal_hold=value)
    assert make_task(scenario="obstacles", goal_hold=0.5).scenario.goal_hold == 0.5


def test_a_sequence_option_of_the_wrong_length_is_a_value_error_and_an_array_is_accepted():
    with pytest.raises(ValueError, match="obstacle_field") as info:
        make_task(scenario="obstacles", obstacle_field=(2.5, 6.5))
    assert not isinstance(info.value, TypeError)
    task = make_task(scenario="obstacles", obstacle_radius=np.array([0.2, 0.3]))
    assert task.scenario.obstacle_radius == (0.2, 0.3)


# ------------------------------------------------------------------ the paper's model
def test_paper_model_is_one_option_for_the_env_and_the_simulator():
    task = make_task(paper_model=True)
    cfg = se.SwarmConfig.scenario("formation").paper_model()
    assert task.config == cfg and cfg.is_paper_model
    assert not se.SwarmConfig.scenario("formation").is_paper_model
    ph, dpd = cfg.physics, cfg.dpd
    assert (ph.contacts, ph.traction, dpd.eps_p_exit, dpd.beta_acc_max) == (False, False, 1.0, math.inf)
    # everything else is kept
    assert dataclasses.replace(dpd, eps_p_exit=2.0, beta_acc_max=100.0) == se.DPDParams()
    custom = make_task(paper_model=True, dpd={"k_dp": 3.0}, mu=0.5, scenario="aggregation")
    assert custom.config.dpd.k_dp == 3.0 and custom.config.physics.mu == 0.5 and custom.config.is_paper_model
    paper_dpd = se.DPDParams(eps_p_exit=1.0, beta_acc_max=math.inf)
    assert make_task(paper_model=True, dpd=paper_dpd).config.is_paper_model


@pytest.mark.parametrize("kwargs, name", [
    ({"contacts": True}, "contacts"),
    ({"traction": True}, "traction"),
    ({"dpd": {"eps_p_exit": 2.0}}, "dpd.eps_p_exit"),
    ({"dpd": {"beta_acc_max": 100.0}}, "dpd.beta_acc_max"),
    ({"dpd": se.DPDParams()}, "dpd.eps_p_exit"),
])
def test_an_option_that_contradicts_paper_model_is_refused_naming_both(kwargs, name):
    with pytest.raises(ValueError, match="paper_model") as info:
        make_task(paper_model=True, **kwargs)
    assert f"{name} = " in str(info.value)
    make_task(**kwargs)  # valid on its own


def test_paper_model_follows_the_papers_equations_and_physics_off_alone_does_not():
    """The oracle of tests/oracle integrates the paper's equations (no bodies, perfect grip,
    the paper's proximity zone, no angular ramp): the paper_model run is it to 1e-9 m; with
    contacts and traction off alone the formation (seed 5300 of the issue) ends more than
    1 m away within 10 s."""
    from oracle import oracle_simulate

    base = se.SwarmConfig.scenario("formation")
    paper = se.simulate(base.paper_model(), 10.0, 5300)
    o = oracle_simulate(base.paper_model(), paper.pos[0][None], paper.beta[0][None], len(paper.t) - 1)
    np.testing.assert_allclose(paper.pos, o["s"][:, 0, :, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(paper.beta, o["s"][:, 0, :, 2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(paper.q_dot, o["s"][:, 0, :, 5:7], rtol=0, atol=1e-9)
    off = se.simulate(base.replace(physics=se.PhysicsParams(contacts=False, traction=False)), 10.0, 5300)
    assert np.hypot(*(off.pos - paper.pos).transpose(2, 0, 1)).max() > 1.0
    assert np.ptp(paper.x) > 1.0  # the swarm really moved


def test_the_readme_and_the_reproduction_use_paper_model():
    from baselines import reproduce

    text = " ".join((ROOT / "README.md").read_text().split())
    at = text.index("paper's model exactly")
    assert "paper_model=True" in text[at - 150: at]
    for name, (_, _, paper) in reproduce.EXPERIMENTS.items():
        assert paper == name.endswith("_ideal")
    for doc in ("docs/model.md", "docs/env.md"):
        assert "paper_model" in (ROOT / doc).read_text(), doc


# ------------------------------------------------------------------ the speed check
MOTORS = [se.MotorParams(), se.MotorParams(B_k=1e-4), se.MotorParams(K_D=0.0), se.MotorParams(B_k=0.0),
          se.MotorParams(K_M=0.05, K_D=0.01, R=1.0, B_k=3e-5)]


@pytest.mark.parametrize("motor", MOTORS, ids=["default", "B_k=1e-4", "K_D=0", "B_k=0", "other"])
@pytest.mark.parametrize("lo, hi", [(0.02, 1.0), (0.05, 1.0), (0.001, 0.01), (0.5, 2.0), (1.0, 1.0)])
def test_the_fastest_motor_factor_is_the_numerical_maximum(motor, lo, hi):
    """The closed form against a bounded scalar search and a dense log grid of the no-load
    speed computed from the coefficients."""
    from scipy.optimize import minimize_scalar

    robot = se.RobotParams(motor=motor)

    def speed(k):
        return robot.coefficients(motor=np.asarray(k, dtype=float)).no_load_speed

    k = motor.fastest_factor(lo, hi)
    assert lo <= k <= hi
    grid = np.geomspace(lo, hi, 20001)
    best = float(np.max(speed(grid)))
    v = float(speed(k))
    assert v >= best * (1 - 1e-12)
    if lo < hi:
        res = minimize_scalar(lambda x: -float(speed(math.exp(x))), bounds=(math.log(lo), math.log(hi)),
                              method="bounded", options={"xatol": 1e-10})
        assert v >= -res.fun * (1 - 1e-12)
        assert v == pytest.approx(max(best, -res.fun), rel=1e-6)


@pytest.mark.parametrize("motor", [(0.02, 1.0), (0.05, 1.0), (0.001, 1.0)])
def test_a_motor_range_whose_speed_peaks_inside_constructs_and_every_reset_succeeds(motor):
    task = make_task(randomize={"motor": motor})
    robot = task.config.robot
    lo, hi = task.randomization.bounds("motor")
    ends = max(float(robot.coefficients(motor=k).no_load_speed) for k in (lo, hi))
    assert task.engine.v_bound > 1.03 * ends  # the peak lies inside: the range's ends miss it
    env = se.parallel_env(randomize={"motor": motor})
    for seed in range(10):
        env.reset(seed=seed)  # checks the drawn robots against the bound
    k = task.randomization.sample(np.random.default_rng(0), 100_000)["motor"]
    assert float(np.max(robot.coefficients(motor=k).no_load_speed)) <= task.engine.v_bound


def test_an_undamped_motor_is_refused():
    with pytest.raises(ValueError, match="MotorParams.B_k = 0.0 and MotorParams.K_D = 0.0"):
        se.MotorParams(B_k=0.0, K_D=0.0)
