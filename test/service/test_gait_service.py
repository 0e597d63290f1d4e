"""GaitService without ROS: cache keys and files, validation on load, de-duplication,
nearest-speed warm starts, failures, unwritable directories, bag names."""
from __future__ import annotations

import json
import math
import os
import threading

import pytest

from bipgait_ros.service import cache as cachemod
from bipgait_ros.service.gait_service import bag_name


def test_refuses_bad_speeds_with_the_range(make_service, fake_pool):
    svc = make_service(min_speed=0.2, max_speed=1.0)
    for bad in (0.0, -1.0, math.nan, math.inf, 0.1, 1.5, "fast"):
        a = svc.get_gait(bad)
        assert a.success is False and a.reason == "out_of_range"
        assert "valid speeds are 0.2 to 1.0 m/s" in a.message
    assert fake_pool.submits == []


def test_solve_then_cache_memory_and_disk(make_service, fake_pool, tmp_path, solved_04):
    svc = make_service()
    first = svc.get_gait(0.4)
    assert first.success, first.message
    assert not first.from_cache and not first.warm_started
    assert first.figures["step_length"] == pytest.approx(solved_04[1].figures["step_length"], rel=1e-12)
    # one number for families of different units: the worst fraction of its tolerance
    assert first.figures["max_violation"] == pytest.approx(solved_04[1].verification["worst_fraction"], rel=1e-12)
    assert 0.0 <= first.figures["max_violation"] < 1.0
    assert set(first.peak_torque) == {"l_hip_pitch", "l_knee_pitch", "l_ankle_pitch",
                                      "r_hip_pitch", "r_knee_pitch", "r_ankle_pitch"}
    files = list((tmp_path / "cache").glob("gait_v0400mmps_*.json"))
    assert len(files) == 1
    data = json.loads(files[0].read_text())
    assert data["summary"]["verified"] is True and data["model_sha256"] == svc.model_sha256
    bag = first.bag_path
    assert bag and os.path.isfile(os.path.join(bag, "metadata.yaml"))
    assert os.path.basename(bag) == bag_name(svc.key_for(0.4), 200.0, 1, 100.0)

    again = svc.get_gait(0.4004)  # same key: 1 mm/s resolution
    assert again.success and again.from_cache and again.bag_path == bag
    assert len(fake_pool.submits) == 1

    # a new service on the same directories serves it from disk, validated
    svc2 = make_service()
    third = svc2.get_gait(0.4)
    assert third.success and third.from_cache and svc2.stats["disk_loads"] == 1
    assert third.figures == pytest.approx(first.figures)
    assert third.bag_path == bag  # the existing recording is reused
    assert len(fake_pool.submits) == 1


def test_recompute_solves_again(make_service, fake_pool):
    svc = make_service()
    assert svc.get_gait(0.4).success
    again = svc.get_gait(0.4, recompute=True)
    assert again.success and not again.from_cache
    assert len(fake_pool.submits) == 2


@pytest.mark.parametrize("damage", ["garbage", "truncated", "other_model", "bad_z", "wrong_key"])
def test_corrupt_or_mismatched_cache_file_is_recomputed(make_service, fake_pool, tmp_path, damage):
    svc = make_service()
    assert svc.get_gait(0.4).success
    path = next((tmp_path / "cache").glob("gait_v0400mmps_*.json"))
    text = path.read_text()
    data = json.loads(text)
    if damage == "garbage":
        path.write_text("{not json")
    elif damage == "truncated":
        path.write_text(text[: len(text) // 2])
    elif damage == "other_model":
        data["model_sha256"] = "0" * 64
        path.write_text(json.dumps(data))
    elif damage == "bad_z":  # parses, right key, but the gait no longer verifies
        data["z"] = [v * 1.05 for v in data["z"]]
        path.write_text(json.dumps(data))
    elif damage == "wrong_key":
        data["key"]["mm_per_s"] = 500
        path.write_text(json.dumps(data))
    svc2 = make_service()
    answer = svc2.get_gait(0.4)
    assert answer.success and not answer.from_cache  # recomputed, not served
    assert svc2.stats["corrupt_entries"] == 1
    assert len(fake_pool.submits) == 2
    # and the recomputed entry replaced the bad file
    cachemod.load_entry(path, svc2.key_for(0.4), svc2.nlp, svc2.options)


def test_concurrent_requests_for_one_speed_solve_once(make_service, fake_pool):
    svc = make_service()
    answers = [None] * 8
    def ask(i):
        answers[i] = svc.get_gait(0.4)
    threads = [threading.Thread(target=ask, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert all(a.success for a in answers)
    assert len(fake_pool.submits) == 1
    assert svc.stats["joined"] + svc.stats["cache_hits"] == 7


def test_new_speed_warm_starts_from_the_nearest_cached(make_service, fake_pool):
    svc = make_service()
    assert svc.get_gait(0.4).success
    answer = svc.get_gait(0.55)
    speed, warm = fake_pool.submits[-1]
    assert speed == pytest.approx(0.55) and warm is not None and warm.speed == pytest.approx(0.4)
    # the fake says infeasible: a named failure, nothing cached or recorded
    assert answer.success is False and answer.reason == "infeasible"
    assert "Infeasible_Problem_Detected" in answer.message and answer.bag_path == ""
    assert svc.entry(0.55) is None and 0.55 not in svc.cached_speeds()
    assert svc.get_gait(0.4).from_cache  # still serving


def test_cancel_of_the_only_waiter_cancels_the_solve(make_service, fake_pool):
    fake_pool.delay = 5.0
    svc = make_service()
    cancel = threading.Event()
    threading.Timer(0.2, cancel.set).start()
    answer = svc.get_gait(0.4, cancel=cancel)
    assert answer.success is False and answer.reason == "cancelled"
    assert fake_pool.cancelled == [1]


def test_cancel_of_one_waiter_keeps_the_solve_for_the_other(make_service, fake_pool):
    fake_pool.delay = 1.0
    svc = make_service()
    other = {}
    t = threading.Thread(target=lambda: other.update(a=svc.get_gait(0.4)))
    t.start()
    cancel = threading.Event()
    threading.Timer(0.2, cancel.set).start()
    mine = svc.get_gait(0.4, cancel=cancel)
    t.join(10)
    assert mine.reason == "cancelled"
    assert other["a"].success and fake_pool.cancelled == []


def test_unwritable_directories_still_serve_from_memory(make_service, fake_pool, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    svc = make_service(cache_dir=str(blocker / "cache"), bag_dir=str(blocker / "bags"))
    assert svc.cache_dir_error and svc.bag_dir_error
    answer = svc.get_gait(0.4)
    assert answer.success and answer.bag_path == ""
    assert "not cached on disk" in answer.message and "not recorded" in answer.message
    assert svc.get_gait(0.4).from_cache


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores directory permissions")
def test_read_only_bag_directory(make_service, tmp_path):
    bags = tmp_path / "ro_bags"
    bags.mkdir()
    bags.chmod(0o555)
    try:
        svc = make_service(bag_dir=str(bags))
        answer = svc.get_gait(0.4)
        assert answer.success and answer.bag_path == "" and "not recorded" in answer.message
    finally:
        bags.chmod(0o755)


def test_bag_names_come_from_the_server():
    key = cachemod.CacheKey(400, "a" * 64, "b" * 64)
    name = bag_name(key, 200.0, 1, 100.0)
    assert name.startswith("gait_v0400mmps_") and name.endswith("_200hz_t100hz")
    from bipgait_ros.export.bag import validate_bag_name
    assert validate_bag_name(name) == name
    assert bag_name(key, 1000.0, 3, 12.5).endswith("_1000hz_t12.5hz_x3")
    assert validate_bag_name(bag_name(key, 1000.0, 3, 12.5))
    # bags whose trajectory differs never share a name
    assert bag_name(key, 200.0, 1, 50.0) != name


def test_key_resolution_and_identity():
    a = cachemod.CacheKey(400, "m", "o")
    assert cachemod.speed_mm(0.4004) == 400 and cachemod.speed_mm(0.4006) == 401
    assert a.file_name != cachemod.CacheKey(400, "m2", "o").file_name
    assert a.file_name != cachemod.CacheKey(400, "m", "o2").file_name
    assert a.speed == 0.4
