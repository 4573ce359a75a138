"""The runner's children get one BLAS thread unless the user chose otherwise
(groundstation.launch.child_env): the pool's extra threads only compete with a flight's chain
on its one core."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from groundstation.launch import SINGLE_THREAD_ENV, Children, child_env


def test_child_env_sets_one_thread_and_keeps_what_the_user_set() -> None:
    env = child_env({"PATH": "/bin", "OPENBLAS_NUM_THREADS": "4"})
    assert env["PATH"] == "/bin"
    assert env["OPENBLAS_NUM_THREADS"] == "4"  # the user's value wins
    assert env["OMP_NUM_THREADS"] == "1" and env["MKL_NUM_THREADS"] == "1"
    assert set(SINGLE_THREAD_ENV) <= set(env)


def test_a_child_imports_numpy_with_a_single_thread(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    out = tmp_path / "threads.txt"
    code = (f"import os, numpy; open({str(out)!r}, 'w').write("
            "str(len(os.listdir('/proc/self/task'))) + ' ' + os.environ['OPENBLAS_NUM_THREADS'])")
    children = Children(tmp_path)
    try:
        children.start("probe", [sys.executable, "-c", code])
        assert children.procs["probe"].wait(timeout=30) == 0, (tmp_path / "probe.log").read_text()
    finally:
        children.close()
    threads, value = out.read_text().split()
    assert value == "1"
    assert threads == "1"  # numpy's import started no BLAS pool (one thread a core without)
