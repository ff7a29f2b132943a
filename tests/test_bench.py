"""The bench's arithmetic on known timings (its end-to-end quick run is `make bench-smoke`,
tests/bench_smoke.py)."""

from autarep_hw.faces.bench.speed import ratios


def test_ratios_from_known_timings() -> None:
    """Hand-computed: slowest step 30 µs over a 10 µs floor = 3; each step over its own calls;
    a peer of 150 µs against smc+momentum's 30 µs = 5× slower; no peer, no ratio."""
    steps = {"smc+momentum": 30.0, "pid+none": 12.0}
    own = {"smc+momentum": 15.0, "pid+none": 0.0}
    got = ratios(steps, 10.0, own, 150.0)
    assert got == {"slowest_step_over_floor": 3.0, "step_over_own_calls": {"smc+momentum": 2.0},
                   "peer_over_smc_momentum": 5.0}
    assert ratios(steps, 10.0, own, None)["peer_over_smc_momentum"] is None
