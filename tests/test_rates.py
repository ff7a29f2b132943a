"""Every supported rate a first-class rate (docs/rates.md): the defaults follow the period, a rate
below the lowest is a one-line error, and on the simulated arm no default run stops falsely —
at 200 Hz the max error stays within 5 × the 1 kHz figure (the ratio of the periods)."""

import math
import tomllib
from pathlib import Path

import pytest

from autarep_hw.config import MIN_RATE_HZ, from_dict, load_config
from autarep_hw.controllers.pbc import PassivityBased
from autarep_hw.controllers.smc import SlidingMode
from autarep_hw.experiment import run_experiment, worst_error_pct
from autarep_hw.faces import tune
from autarep_hw.observers import MAX_BANDWIDTH_STEP, observer_class
from tests.test_cli import autarep

EXAMPLES = Path(__file__).parents[1] / "autarep_hw" / "examples"
SCENARIOS = ("default.toml", "moving_sines.toml")


def at_rate(name: str, controller: str, observer: str, rate_hz: float,
            observer_params: dict[str, float] | None = None, **gains: float):
    """An example at ``rate_hz`` with the law and observer set (``gains``: in [controller],
    ``observer_params`` in [observer])."""
    doc = tomllib.loads((EXAMPLES / name).read_text())
    doc["controller"] = {"type": controller, **gains}
    doc["observer"] = {"type": observer, **(observer_params or {})}
    doc["loop"]["rate_hz"] = rate_hz
    return from_dict(doc, name)


@pytest.mark.parametrize("rate_hz", [1000.0, 500.0, 400.0])
def test_above_the_break_rates_the_defaults_are_the_shipped_gains(rate_hz) -> None:
    dt = 1.0 / rate_hz
    assert SlidingMode.defaults(dt) == SlidingMode.GAINS
    assert PassivityBased.defaults(dt) == PassivityBased.GAINS
    for kind in ("paper", "ndob", "momentum"):
        cls = observer_class(kind)
        assert cls.defaults(dt) == cls.PARAMS


@pytest.mark.parametrize("rate_hz", [100.0, 200.0, 250.0])
def test_below_them_each_loop_gain_times_the_period_is_held_at_its_bound(rate_hz) -> None:
    dt = 1.0 / rate_hz
    smc = SlidingMode.defaults(dt)
    assert (smc["zeta"] + smc["k"] / smc["phi"]) * dt == pytest.approx(
        SlidingMode.MAX_REACHING_STEP)
    assert smc["zeta"] / smc["k"] == pytest.approx(30.0 / 40.0)      # scaled together
    assert {k: smc[k] for k in ("lambda", "integral", "phi")} == {
        k: SlidingMode.GAINS[k] for k in ("lambda", "integral", "phi")}
    kd = PassivityBased.defaults(dt)["kd"]
    assert kd == pytest.approx(min(100.0, PassivityBased.MAX_DAMPING_STEP * rate_hz))
    for kind, key in (("paper", "cutoff_hz"), ("ndob", "bandwidth_hz"),
                      ("momentum", "bandwidth_hz")):
        bandwidth = observer_class(kind).defaults(dt)[key]
        assert 2 * math.pi * bandwidth * dt == pytest.approx(MAX_BANDWIDTH_STEP)


def test_a_gain_the_file_sets_is_used_as_set_at_any_rate() -> None:
    config = at_rate("default.toml", "smc", "momentum", 200.0, zeta=30.0)
    gains = config.make_controller().gains
    assert gains["zeta"][0] == 30.0                                # the file's
    assert gains["k"][0] == pytest.approx(SlidingMode.defaults(1 / 200.0)["k"])   # the rate's
    line = config.rate_defaults()
    assert line is not None and "zeta" not in line and "k 24.35 (shipped 40)" in line
    assert at_rate("default.toml", "smc", "momentum", 1000.0).rate_defaults() is None


@pytest.mark.parametrize("name", SCENARIOS)
@pytest.mark.parametrize("controller", ["smc", "pbc"])
def test_at_200_hz_no_false_stop_and_at_most_five_times_the_1_khz_error(name,
                                                                       controller) -> None:
    """Collision detection on, as shipped. Measured (docs/rates.md): 2.0–3.2 × on both
    scenarios, both laws, every observer; with the 1 kHz gains SMC stopped as a collision."""
    fast = run_experiment(at_rate(name, controller, "momentum", 1000.0)).summary
    slow = run_experiment(at_rate(name, controller, "momentum", 200.0)).summary
    assert fast["stop_reason"] == slow["stop_reason"] == "completed", slow["message"]
    assert worst_error_pct(slow) <= 5 * worst_error_pct(fast), (worst_error_pct(slow),
                                                                worst_error_pct(fast))


def test_with_the_1_khz_gains_at_200_hz_smc_stops_as_a_collision() -> None:
    """What the rate's defaults prevent: the shipped gains and bandwidth set by hand at 200 Hz
    chatter, and the observer's d̂ passes 0.9 τmax on a healthy arm."""
    config = at_rate("moving_sines.toml", "smc", "momentum", 200.0,
                     observer_class("momentum").PARAMS, **SlidingMode.GAINS)
    assert run_experiment(config).summary["stop_reason"] == "collision"


def test_at_the_lowest_rate_every_observer_runs_without_a_stop() -> None:
    for controller in ("smc", "pbc"):
        for observer in ("paper", "ndob", "momentum"):
            summary = run_experiment(at_rate("moving_sines.toml", controller, observer,
                                             MIN_RATE_HZ)).summary
            assert summary["stop_reason"] == "completed", (controller, observer,
                                                           summary["message"])


def test_a_rate_below_the_lowest_is_a_one_line_error_naming_the_rate(tmp_path: Path) -> None:
    path = tmp_path / "slow.toml"
    path.write_text((EXAMPLES / "default.toml").read_text().replace("rate_hz = 1000.0",
                                                                    "rate_hz = 50.0"))
    out = autarep("sim", "--config", str(path))
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
    assert f"{path}: [loop] rate_hz: 50 Hz is below 100 Hz" in out.stderr
    assert "use 100 Hz or more" in out.stderr


def test_sim_says_which_defaults_the_rate_chose() -> None:
    out = autarep("sim", "--config", str(EXAMPLES / "qemu_200hz.toml"), "--duration", "1.2")
    assert out.returncode == 0, out.stderr
    first = out.stdout.splitlines()[0]
    assert first == ("at 200 Hz the defaults follow the period (docs/rates.md): [controller] "
                     "smc k 24.35 (shipped 40), zeta 18.26 (shipped 30); [observer] momentum "
                     "bandwidth_hz 31.83 (shipped 46)")
    assert "completed" in out.stdout
    assert "defaults follow" not in autarep("sim", "--duration", "1.2").stdout


def test_tune_searches_around_the_rates_defaults() -> None:
    config = load_config(EXAMPLES / "qemu_200hz.toml")
    ranges = {g.key: (g.low, g.high) for g in tune.default_gains(config)}
    k = SlidingMode.defaults(1 / 200.0)["k"]
    assert ranges["k"] == pytest.approx((k / tune.RANGE_FACTOR, k * tune.RANGE_FACTOR))
