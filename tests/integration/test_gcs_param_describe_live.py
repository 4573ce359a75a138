"""``gcs param list --describe`` against the real autopilot and emulator (issue 15): every
parameter either program serves is described by the one table, with its unit."""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
from test_gcs_stack import Stack, gcs

from qball_common.param_table import AUTOPILOT, SIMULATOR, ParamSpec


@pytest.fixture(scope="module")
def stack() -> Iterator[Stack]:
    st = Stack(("cli",))
    try:
        yield st.start()
    finally:
        st.close()


@pytest.mark.parametrize(("component", "table"), [(1, AUTOPILOT), (25, SIMULATOR)],
                         ids=["autopilot", "emulator"])
def test_every_served_parameter_is_described(stack: Stack, component: int,
                                             table: tuple[ParamSpec, ...]) -> None:
    ep = stack.endpoint("cli")
    r = gcs(ep, "--timeout", "5", "param", "list", "--describe", "--component", str(component))
    assert r.returncode == 0, (r.stderr, stack.logs())
    lines = r.stdout.strip().splitlines()
    assert lines[-1] == f"param list: {len(table)} parameters of 1/{component}"  # none unknown
    by_name = {ln.split()[0]: ln for ln in lines[:-1]}
    assert list(by_name) == [s.name for s in table]  # the served order is the table's
    for s in table:
        assert s.description in by_name[s.name]
        assert by_name[s.name].split()[2] == (s.unit.split()[0] if s.unit else "-")
    got = json.loads(gcs(ep, "--timeout", "5", "param", "list", "--describe", "--json",
                         "--component", str(component)).stdout)
    assert all(got[s.name]["unit"] == s.unit and got[s.name]["description"] == s.description
               for s in table)
    assert all(s.min <= got[s.name]["value"] <= s.max for s in table)
