"""`autarep reproduce` and `autarep sweep`: the paper's table beaten on the stated scenario."""

import csv
import json
from pathlib import Path

import pytest

from autarep_hw.config import default_config
from autarep_hw.faces.cli import main
from autarep_hw.faces.sweep import Variation, sweep

# one worker runs the module's tests under xdist, so they share one reproduce run (below)
pytestmark = pytest.mark.xdist_group("reproduce")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """One `autarep reproduce` for the module's tests (the whole set of runs, ~25 s on one
    local process: the figures do not depend on how many run them) — its output folder and what
    it printed."""
    import contextlib
    import io
    out = tmp_path_factory.mktemp("reproduce")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["reproduce", "--out", str(out), "--workers", "1"]) == 0
    return out, printed.getvalue()


def test_reproduce_beats_the_paper(reproduced: tuple[Path, str]) -> None:
    tmp_path, printed = reproduced
    table = json.loads((tmp_path / "table1.json").read_text())
    smc, pbc = table["smc"], table["pbc"]
    assert smc["with_do"] <= 0.1 and pbc["with_do"] <= 0.8          # the paper: 0 and 0.8
    assert smc["without_do"] >= 5 * smc["with_do"]
    assert pbc["without_do"] >= 5 * pbc["with_do"]
    observers = {(r["controller"], r["observer"]) for r in table["rows"]}
    assert observers == {(c, o) for c in ("smc", "pbc")
                         for o in ("none", "paper", "ndob", "momentum")}
    for r in table["rows"]:
        assert r["stop_reason"] == "completed"
        assert {"rms_error_rad", "settling_time_s", "rms_torque_nm", "chattering_nm_per_s",
                "observer_rms_error_nm"} <= set(r)
    scenario = table["scenario"]
    assert scenario["plant"]["mass_scale"] == 1.10 and scenario["loop"]["rate_hz"] == 1000.0
    assert scenario["disturbance"][0]["amplitude_nm"] == [2.0, 4.0, 2.0, 0.8, 0.2]
    for name in ("fig3_smc_step_waist", "fig4_smc_ramp_sine", "fig5_pbc_step_shoulder",
                 "fig6_pbc_sine_ramp", "fig8_do_estimate", "fig9_with_without_do",
                 "fig12_arm_poses"):
        data = (tmp_path / f"{name}.png").read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert "| SMC | none |" in (tmp_path / "table1.md").read_text()
    # the delay margin: its zero-delay end is Table 1; one period of delay keeps every DO run
    # stable and within 2x of its zero-delay error
    margin = json.loads((tmp_path / "delay_margin.json").read_text())
    assert margin["delay_periods"][0] == 0.0 and margin["delay_periods"][-1] == 2.0
    for r in table["rows"]:
        key = f"{r['controller']}+{r['observer']}"
        assert margin["runs"][key][0] == r["max_error_pct"]
        assert all(margin["stable"][key])
        assert margin["ratio_at_one_period"][key] <= 2.0
    assert (tmp_path / "fig10_delay_margin.png").read_bytes()[:4] == b"\x89PNG"
    # what a rate costs (issue 40): no run stops at any rate, and at 200 Hz every error is
    # within 5 × (the ratio of the periods) of its 1 kHz figure; the 1 kHz end is Table 1
    rates = json.loads((tmp_path / "rates.json").read_text())
    assert rates["rates_hz"] == [100.0, 200.0, 500.0, 1000.0]
    assert len(rates["runs"]) == 2 * len(table["rows"])
    assert all(stop == "completed" for stops in rates["stops"].values() for stop in stops)
    assert max(rates["ratio_200_to_1000"].values()) <= 5.0
    for r in table["rows"]:
        assert rates["runs"][f"default {r['controller']}+{r['observer']}"][-1] == \
            r["max_error_pct"]
    assert (tmp_path / "fig13_error_vs_rate.png").read_bytes()[:4] == b"\x89PNG"
    # pick and place (issue 42): every run completes, and with each DO the tool's largest
    # error while carrying the block is at most a quarter of the error without
    pick = json.loads((tmp_path / "pick_and_place.json").read_text())
    assert [r["observer"] for r in pick["rows"]] == ["none", "paper", "ndob", "momentum"]
    assert all(r["stop_reason"] == "completed" for r in pick["rows"])
    assert all(pick["carrying_ratio"][o] <= 0.25 for o in ("paper", "ndob", "momentum"))
    assert (tmp_path / "fig14_pick_and_place.png").read_bytes()[:4] == b"\x89PNG"
    assert "improvement" in printed


def test_committed_table_matches_a_fresh_run(reproduced: tuple[Path, str]) -> None:
    committed = json.loads((Path(__file__).parents[1] / "docs" / "figures" / "table1.json")
                           .read_text())
    fresh = json.loads((reproduced[0] / "table1.json").read_text())
    # Encoder quantisation makes the runs sensitive to the last bit of floating point (one count
    # more or less); NumPy picks SIMD kernels per CPU, so another machine may differ by a few %.
    for c in ("smc", "pbc"):
        assert fresh[c]["with_do"] == pytest.approx(committed[c]["with_do"], rel=0.15)
        assert fresh[c]["without_do"] == pytest.approx(committed[c]["without_do"], rel=0.05)


def test_sweep_writes_csv_and_plot(tmp_path: Path) -> None:
    assert main(["sweep", "--vary", "plant.mass_scale=0.9:1.3:3", "--seeds", "2",
                 "--out", str(tmp_path)]) == 0
    with (tmp_path / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 2 * 2
    assert {r["observer"] for r in rows} == {"none", "momentum"}
    assert {r["plant.mass_scale"] for r in rows} == {"0.9", "1.1", "1.3"}
    for point in {r["plant.mass_scale"] for r in rows}:
        mine = [r for r in rows if r["plant.mass_scale"] == point]
        without = max(float(r["max_error_pct"]) for r in mine if r["observer"] == "none")
        with_do = max(float(r["max_error_pct"]) for r in mine if r["observer"] != "none")
        assert with_do * 5 < without
    assert (tmp_path / "sweep_plant_mass_scale.png").read_bytes()[:4] == b"\x89PNG"


def test_sweep_workers_sets_the_local_processes(tmp_path: Path, monkeypatch, capsys) -> None:
    """--workers N: that many local processes (never more than there are runs); 0 or with
    --dask is a one-line error, exit 2."""
    from concurrent.futures import ProcessPoolExecutor

    from autarep_hw.faces import jobs
    asked: list[int | None] = []

    class Recorded(ProcessPoolExecutor):
        def __init__(self, max_workers: int | None = None) -> None:
            asked.append(max_workers)
            super().__init__(max_workers)

    monkeypatch.setattr(jobs, "ProcessPoolExecutor", Recorded)
    for workers, expected in (("1", 1), ("7", 4)):
        assert main(["sweep", "--vary", "plant.mass_scale=1.0,1.2", "--workers", workers,
                     "--out", str(tmp_path)]) == 0
        assert asked.pop() == expected
        with (tmp_path / "sweep.csv").open() as f:
            assert len(list(csv.DictReader(f))) == 4
    capsys.readouterr()
    with pytest.raises(SystemExit) as parse_error:          # argparse: usage, then the error
        main(["sweep", "--vary", "plant.mass_scale=1.0", "--workers", "0", "--out",
              str(tmp_path)])
    assert parse_error.value.code == 2
    assert "--workers: must be ≥ 1" in capsys.readouterr().err.strip().splitlines()[-1]
    assert main(["sweep", "--vary", "plant.mass_scale=1.0", "--workers", "2", "--dask",
                 "tcp://localhost:1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--workers is for local processes" in err[0]


def test_sweep_on_a_dask_cluster(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    config = default_config().override(duration_s=1.5)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        results = sweep(config, [Variation.parse("plant.mass_scale=1.0,1.2")], 1, tmp_path,
                        client.get_executor())
    assert [r.job.tag["plant.mass_scale"] for r in results] == [1.0, 1.0, 1.2, 1.2]
    assert all(r.summary["stop_reason"] == "completed" for r in results)


@pytest.mark.parametrize("bad", ["plant.mass_scale", "mass_scale=1:2:3", "plant.mass_scale=a:b:3",
                                 "plant.mass_scal=1,2", "plant.mass_scale=-1,1"])
def test_bad_vary_exits_2(tmp_path: Path, bad: str, capsys) -> None:
    assert main(["sweep", "--vary", bad, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ("--vary" in err[0] or "mass_scal" in err[0])


def test_vary_keeps_integers_integers() -> None:
    assert Variation.parse("plant.encoder_counts_per_rev=4096,65536").values == (4096, 65536)
    assert Variation.parse("plant.seed=0:4:5").values == (0, 1, 2, 3, 4)
    assert Variation.parse("plant.mass_scale=1:2:3").values == (1.0, 1.5, 2.0)
    assert Variation.parse("plant.mass_scale=0.9,1").values == (0.9, 1)


def test_sweep_over_an_observer_parameter(tmp_path: Path) -> None:
    results = sweep(default_config().override(duration_s=1.2),
                    [Variation.parse("observer.bandwidth_hz=10,40")], 1, tmp_path, workers=1)
    assert [(r.job.tag["observer.bandwidth_hz"], r.summary["observer"]) for r in results] == \
        [(10, "none"), (10, "momentum"), (40, "none"), (40, "momentum")]
    assert results[1].summary["gains"]["observer"]["bandwidth_hz"] == [10.0] * 5


def test_readme_shows_the_committed_table() -> None:
    root = Path(__file__).parents[1]
    table = (root / "docs" / "figures" / "table1.md").read_text().strip()
    assert table in (root / "README.md").read_text()
