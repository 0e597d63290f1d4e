"""bipgait sweep on a LocalCluster of two workers (issue 15): a 2 x 2 x 3 study, a worker
killed mid-sweep, a restart that solves nothing, and the node's seed table from it.

Lean on purpose: the paper's formulation with 4 + 6 knots (a cold solve ~5 s, a warm one
~0.5 s here; with the gait-quality defaults cold solves at 0.9-1.1 m/s made this module's
fixture take 752 s at load 5-7) and varied fields (knee torque limit, friction) that enter
the NLP's bounds only, so the four variants share one compiled set of derivative blocks;
a mass or length would compile its own (15-50 s each; docs/SWEEP.md). The sweep's
machinery is under test here, not the gaits' quality.
"""
import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from bipgait_ros.gait.nlp import GaitOptions
from bipgait_ros.resources import packaged_robot_file
from bipgait_ros.studies import store
from bipgait_ros.studies.sweep import dask_client, plan_study, run_study

OPTIONS = GaitOptions.paper(knots_ds=4, knots_ss=6)
VARY = ["limits.torque.knee=150,400", "ground.friction=0.5,0.7"]
SPEEDS = "0.9,1.0,1.1"


def _rows_on_disk(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(out.glob("variants/*/v*/row.json"))]


class WorkerKiller(threading.Thread):
    """Kills (SIGKILL) the worker that wrote the first row.json, right after it did: its
    variant's chain is then mid-way (its cold middle speed settled, two warm ones to go)."""

    def __init__(self, client, out: Path):
        super().__init__(daemon=True)
        self.client, self.out = client, out
        self.victim: dict | None = None
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            rows = _rows_on_disk(self.out)
            if rows:
                row = rows[0]
                pid = self.client.run(os.getpid, workers=[row["worker"]])[row["worker"]]
                os.kill(pid, signal.SIGKILL)
                self.victim = {"variant": row["variant"], "worker": row["worker"], "pid": pid,
                               "settled": [r["speed"] for r in _rows_on_disk(self.out)
                                           if r["variant"] == row["variant"]]}
                return
            time.sleep(0.02)


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2, dashboard_address="127.0.0.1:0") as client:
        assert len(client.scheduler_info()["workers"]) == 2
        yield client


@pytest.fixture(scope="module")
def killed_sweep(tmp_path_factory, client):
    out = tmp_path_factory.mktemp("sweep") / "out"
    study = plan_study(packaged_robot_file(), VARY, SPEEDS, out, OPTIONS, gait_plots=False)
    killer = WorkerKiller(client, out)
    killer.start()
    try:
        first = run_study(study, client)
    finally:
        killer.stop.set()
        killer.join(30)
    first_rows = {(r["variant"], r["speed"]): r for r in _rows_on_disk(out)}
    mtimes = {p: p.stat().st_mtime_ns for p in out.glob("variants/*/v*/row.json")}
    second = run_study(study, client)  # the restart, same arguments
    return study, first, second, killer.victim, first_rows, mtimes


def test_a_killed_worker_costs_one_retry_of_its_variant_and_no_row(killed_sweep):
    study, first, _, victim, rows, _ = killed_sweep
    assert victim is not None, "no worker was killed"
    assert first.task_failures == []
    assert len(rows) == 12  # 2 x 2 variants x 3 speeds, each once
    assert all(r["verified"] for r in rows.values()), [r["failure"] for r in rows.values()]
    mine = [r for (name, _), r in rows.items() if name == victim["variant"]]
    # what the killed attempt had settled stays as it wrote it; the retry solved the rest
    before = [r for r in mine if r["speed"] in victim["settled"]]
    assert before and all(r["attempt"] == 1 and r["worker"] == victim["worker"] for r in before)
    after = [r for r in mine if r["speed"] not in victim["settled"]]
    assert after and all(r["attempt"] == 2 and r["worker"] != victim["worker"] for r in after)
    # the other variants never failed
    assert all(r["attempt"] == 1 for (name, _), r in rows.items() if name != victim["variant"])
    # chains as the atlas: the middle speed cold, its neighbours warm from it
    for r in rows.values():
        if r["variant"] != victim["variant"]:
            assert r["warm_from"] == (None if r["speed"] == 1.0 else 1.0)


def test_the_restart_solves_nothing_and_every_row_is_verified_once(killed_sweep):
    study, first, second, _, rows, mtimes = killed_sweep
    assert second.submitted == 0 and second.solved == 0 and second.task_failures == []
    assert all(p.stat().st_mtime_ns == t for p, t in mtimes.items())  # nothing rewritten
    table = store.read_table(study.out / store.TABLE_FILE)
    assert len(table) == 12
    assert not table.duplicated(["variant", "speed"]).any()
    assert table["verified"].all()
    assert set(table["limits.torque.knee"]) == {150.0, 400.0} and set(table["ground.friction"]) == {0.5, 0.7}
    for _, r in table.iterrows():
        assert r["step_length"] == pytest.approx(r["speed"] * r["step_time"], rel=1e-9)  # eq. (52)
        assert r["robot_sha256"] == rows[(r["variant"], r["speed"])]["robot_sha256"]
        assert r["solve_time_s"] > 0 and r["worker"].startswith("tcp://127.0.0.1:")
        assert r["peak_torque.u5"] <= 150.0 * (1 + 1e-6) or r["limits.torque.knee"] == 400.0


def test_every_gait_directory_and_variant_robot_file_is_written(killed_sweep):
    study, *_ = killed_sweep
    for variant in study.variants:
        vdir = store.variant_dir(study.out, variant.name)
        assert (vdir / store.ROBOT_FILE).read_text() == variant.robot_text
        for v in study.speeds:
            gdir = vdir / store.gait_dir_name(v)
            assert {p.name for p in gdir.iterdir()} == {"gait.json", "samples.csv", "solution.json", "row.json"}
            gait = json.loads((gdir / "gait.json").read_text())
            assert gait["verified"] and gait["model_sha256"] == variant.robot_sha256
    png = (study.out / "sweep_vs_speed.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 20_000
    assert (study.out / "heatmap_energy_per_meter_v1.000.png").read_bytes().startswith(b"\x89PNG")


def test_the_seed_table_is_the_matching_variants_verified_gaits(killed_sweep, tmp_path):
    from bipgait_ros.service.gait_service import GaitService
    from bipgait_ros.service.settings import ServiceSettings
    from bipgait_ros.studies.seed import SeedError, seed_table

    study, *_ = killed_sweep
    variant = study.variants[2]
    robot_file = tmp_path / "deployed.yaml"
    robot_file.write_text(variant.robot_text)  # a byte-identical copy of the variant's file
    table = seed_table(study.out, robot_file)
    assert [g.speed for g in table] == [0.9, 1.0, 1.1]
    assert all(g.summary["model_sha256"] == variant.robot_sha256 for g in table)
    with pytest.raises(SeedError, match="none of its 4 variants has this robot file"):
        seed_table(study.out, packaged_robot_file())

    class NoSolves:  # the pool: every answer below must come from the seeded cache
        def submit(self, *a, **k):
            raise AssertionError("the node solved although the sweep seeded this speed")

        def wait_ready(self, timeout=None):
            return True

        def close(self):
            pass

    settings = ServiceSettings(robot_file=str(robot_file), cache_dir=str(tmp_path / "cache"),
                               bag_dir=str(tmp_path / "bags"), knots_ds=4, knots_ss=6, formulation="paper",
                               seed_dir=str(study.out), stream_on_success=False)
    service = GaitService(settings, pool=NoSolves())
    try:
        assert service.cached_speeds() == [0.9, 1.0, 1.1]
        answer = service.get_gait(1.0)
        assert answer.success and answer.from_cache
        assert answer.cycle.figures["J"] == pytest.approx(table[1].summary["J"], rel=1e-12)
    finally:
        service.close()
    # other solver options: nothing seeded, the node still starts
    other = GaitService(ServiceSettings(robot_file=str(robot_file), cache_dir=str(tmp_path / "c2"),
                                        bag_dir=str(tmp_path / "bags"), seed_dir=str(study.out)),
                        pool=NoSolves())
    try:
        assert other.cached_speeds() == []
    finally:
        other.close()


def test_a_task_that_fails_twice_is_recorded_with_its_reason_and_retried_by_the_next_run(client, tmp_path):
    import dataclasses

    study = plan_study(packaged_robot_file(), ["limits.torque.hip=390"], "0.9,1.0", tmp_path / "out", OPTIONS)
    other = plan_study(packaged_robot_file(), ["limits.torque.hip=391"], "0.9,1.0", tmp_path / "x", OPTIONS)
    # a task whose variant does not match its robot file: the worker refuses it, every time
    broken = dataclasses.replace(study.variants[0], robot=other.variants[0].robot)
    study = dataclasses.replace(study, variants=(broken,))
    outcome = run_study(study, client)
    assert len(outcome.task_failures) == 1 and "hash differs" in outcome.task_failures[0]
    assert outcome.submitted == 2  # the first attempt and one retry
    rows = _rows_on_disk(study.out)
    assert [r["speed"] for r in rows] == [0.9, 1.0]
    for r in rows:
        assert not r["verified"] and r["failure_reason"] == store.TASK_FAILED
        assert "failed twice" in r["failure"] and "is not the variant's robot file" in r["failure"]
    table = store.read_table(study.out / store.TABLE_FILE)
    assert list(table["failure_reason"]) == [store.TASK_FAILED] * 2
    # a recorded task failure is a missing result: the next run submits the variant again
    assert run_study(study, client).submitted == 2
