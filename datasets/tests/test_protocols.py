"""The protocol schema and the source's five protocols written in it (Section 5.4)."""

from __future__ import annotations

import copy
import json
from typing import Any

import pytest

from brass import NotFound
from brass_datasets import ycb
from brass_datasets.cli import main as datasets_main
from brass_datasets.errors import ProtocolError
from brass_datasets.protocol import (
    ExecutorKind,
    TaskProtocol,
    bundled_protocols,
    find_protocol,
    parse_protocol,
)

SOURCE_TASKS = ["block-pick-and-place", "grasp-shapes-and-sizes",
                "peg-insertion-learned-policy", "pour-pitcher-to-mug", "table-setting"]


def _raw(name: str = "pour-pitcher-to-mug") -> dict[str, Any]:
    return copy.deepcopy(find_protocol(name).model_dump(mode="json"))


def test_the_five_protocols_of_the_source() -> None:
    protocols = bundled_protocols()
    assert sorted(protocols) == SOURCE_TASKS
    for protocol in protocols.values():
        assert protocol.schema_version == "1" and protocol.version == "1.0.0"
        assert protocol.procedure and protocol.scoring_rule.evidence
        for placed in protocol.setup_description.objects:
            assert placed.ycb_id is not None
            assert ycb.find(placed.ycb_id).id_text == placed.ycb_id  # ids of Table 5.1
    assert find_protocol("table-setting").executor_description.executor is ExecutorKind.ANY


def test_round_trip() -> None:
    protocol = find_protocol("block-pick-and-place")
    assert parse_protocol(protocol.model_dump_json()) == protocol


@pytest.mark.parametrize(("path", "named"), [
    (("task_description",), "task_description"),
    (("setup_description",), "setup_description"),
    (("executor_description",), "executor_description"),
    (("procedure",), "procedure"),
    (("execution_constraints",), "execution_constraints"),
    (("scoring_rule",), "scoring_rule"),
    (("setup_description", "objects"), "setup_description.objects"),
    (("scoring_rule", "evidence"), "scoring_rule.evidence"),
    (("executor_description", "initial_state"), "executor_description.initial_state"),
])
def test_incomplete_protocols_name_the_missing_field(path: tuple[str, ...], named: str) -> None:
    raw = _raw()
    parent = raw
    for key in path[:-1]:
        parent = parent[key]
    del parent[path[-1]]
    with pytest.raises(ProtocolError) as caught:
        parse_protocol(raw)
    assert caught.value.message == (f"protocol 'pour-pitcher-to-mug': missing field(s) "
                                    f"[{named!r}]")
    assert caught.value.status == 422


def test_wrong_values_name_the_field() -> None:
    raw = _raw()
    raw["procedure"] = []
    with pytest.raises(ProtocolError, match="field 'procedure': List should have at least 1"):
        parse_protocol(raw)
    raw = _raw()
    raw["scoring_rule"]["primary_metric"] = "style_points"
    with pytest.raises(ProtocolError, match="'style_points' is not one of"):
        parse_protocol(raw)
    raw = _raw()
    raw["schema_version"] = "7"
    with pytest.raises(ProtocolError, match="schema_version"):
        parse_protocol(raw)
    raw = _raw()
    raw["surprise"] = 1
    with pytest.raises(ProtocolError, match="surprise"):
        parse_protocol(raw)


def test_unknown_protocol() -> None:
    with pytest.raises(NotFound, match="protocols: \\['block-pick-and-place'"):
        find_protocol("juggling")


def test_cli_shows_protocols(capsys: pytest.CaptureFixture[str]) -> None:
    assert datasets_main(["bench", "protocols"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in SOURCE_TASKS)
    assert datasets_main(["bench", "protocols", "table-setting"]) == 0
    shown = TaskProtocol.model_validate(json.loads(capsys.readouterr().out))
    assert shown == find_protocol("table-setting")
