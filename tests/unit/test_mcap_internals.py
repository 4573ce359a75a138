"""groundstation.mcap_internals: the lean MCAP writer's hold on mcap's private state."""

from __future__ import annotations

import pytest
from mcap.writer import Writer

from groundstation import mcap_internals as mc


def test_installed_mcap_still_offers_what_the_lean_writer_relies_on() -> None:
    found = mc.problems()
    assert found == [], (
        f"mcap {mc.MCAP_VERSION} changed what groundstation.mcap_internals relies on: "
        f"{found}; adapt FastWriter (and the bound in pyproject.toml) before upgrading")


def test_a_renamed_private_method_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(Writer, "_Writer__finalize_chunk")
    found = mc.problems()
    assert found == ["Writer has no _Writer__finalize_chunk"]


def test_without_the_private_state_the_library_path_runs(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import io

    monkeypatch.delattr(Writer, "_Writer__finalize_chunk")
    w = mc.FastWriter(io.BytesIO())
    assert not w.fast
