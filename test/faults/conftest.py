"""Fixtures of the fault suite: real ``bipgait_node`` processes over loopback DDS (the
session's domain, see test/conftest.py), each with directories of its own, seeded from
one cache solved once per session (0.4, 0.45 and 0.5 m/s), and in-process clients.

Every wait is bounded; a node that must not die is checked alive after each test.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from faultlib import (SEED_SPEEDS, Clients, publisher_gids, root_conftest,  # noqa: F401
                      wait_for_new_node, wait_for_service)


@pytest.fixture(scope="session")
def clients(ros_node):
    c = Clients("bipgait_faults_clients")
    yield c
    c.close()


@pytest.fixture(scope="session")
def seed_cache(request, test_tmp_dir, ros_env, clients):
    """A cache directory holding the gaits at SEED_SPEEDS, solved once per session by a
    node of its own (later nodes copy it)."""
    cache = test_tmp_dir / "faults_seed_cache"
    proc = root_conftest(request.config).start_node(ros_env, test_tmp_dir, "bipgait_seed", [
        "-p", f"cache_dir:={cache}", "-p", f"bag_dir:={test_tmp_dir / 'faults_seed_bags'}",
        "-p", "stream_on_success:=false"])
    try:
        wait_for_service(proc, clients, "/bipgait_seed/get_gait")
        for v in SEED_SPEEDS:
            r = clients.get_gait("/bipgait_seed/get_gait", v)
            assert r.success, r.message
    finally:
        proc.stop()
    return cache


@pytest.fixture
def fault_dirs(seed_cache, tmp_path):
    """(cache_dir seeded with the session's gaits, empty bag_dir) for one test."""
    cache = tmp_path / "cache"
    shutil.copytree(seed_cache, cache)
    bags = tmp_path / "bags"
    bags.mkdir()
    return cache, bags


@pytest.fixture
def fault_node(node_factory, fault_dirs, clients):
    """``fault_node(name, *params)`` starts a node on this test's directories (params as
    ``name:=value``) and waits for its ~/get_gait; the node is stopped after the test."""

    def start(name: str, *params: str, cache: Path | None = None, bags: Path | None = None):
        c, b = fault_dirs
        args = ["-p", f"cache_dir:={cache or c}", "-p", f"bag_dir:={bags or b}"]
        for p in params:
            args += ["-p", p]
        known = publisher_gids(clients, f"/{name}/joint_states")  # a killed one's ghosts
        proc = node_factory(name=name, extra_args=args)
        wait_for_new_node(proc, clients, name, known)
        return proc

    return start
