"""docs/protocol.md is the human-readable spec: its tables must say what the code does."""

from __future__ import annotations

import re
from pathlib import Path

import msgspec
import pytest

from protocol.codes import ControlFlags, ErrorCode, FaultCode, SampleStatus
from protocol.layouts import (
    CONTROL_BASE,
    CONTROL_BASE_FIELDS,
    CONTROL_EXTRA_FIELDS,
    CONTROL_LAYOUTS,
    SAMPLE_BASE,
    SAMPLE_BASE_FIELDS,
    SAMPLE_EXTRA_FIELDS,
    SAMPLE_LAYOUTS,
)
from protocol.management import COUNTER_NAMES, MESSAGE_TYPES, PROTOCOL_VERSION, REPLY_TYPES, Request

DOC = (Path(__file__).parent.parent / "docs" / "protocol.md").read_text()
#: the doc's vocabulary for struct codes
TYPE_NAMES = {"h": "int16", "H": "uint16", "I": "uint32", "f": "float32"}


def table_after(heading: str) -> list[list[str]]:
    """Rows (cells stripped of backticks) of the first table after a heading."""
    start = DOC.index(heading)
    rows = []
    for line in DOC[start:].splitlines()[1:]:
        if line.startswith("|"):
            cells = [c.strip().replace("`", "") for c in line.strip().strip("|").split("|")]
            if not set("".join(cells)) <= set("-: "):
                rows.append(cells)
        elif rows:
            break
    return rows[1:]  # without the header


def test_base_packets():
    rows = {r[0]: r for r in table_after("### Base packets")}
    assert rows["sample"][2:4] == [str(SAMPLE_BASE.size), ">4h"] and SAMPLE_BASE.format == ">4h"
    assert rows["control"][2:4] == [str(CONTROL_BASE.size), ">4f"] and CONTROL_BASE.format == ">4f"


@pytest.mark.parametrize(
    ("heading", "base", "extras", "layouts"),
    [
        ("#### Sample fields", SAMPLE_BASE_FIELDS, SAMPLE_EXTRA_FIELDS, SAMPLE_LAYOUTS),
        ("#### Control fields", CONTROL_BASE_FIELDS, CONTROL_EXTRA_FIELDS, CONTROL_LAYOUTS),
    ],
)
def test_field_tables(heading, base, extras, layouts):
    rows = table_after(heading)
    fields = [*base, *extras]
    assert [r[3] for r in rows] == [f.name for f in fields]
    largest = layouts[max(layouts)]
    for row, f in zip(rows, fields, strict=True):
        offset, size, type_name, name, from_size = row[:5]
        assert int(offset) == largest.offset(name)
        assert int(size) == f.size and type_name == TYPE_NAMES[f.code]
        smallest = min(n for n, L in layouts.items() if L.has(name))
        assert int(from_size) == smallest


@pytest.mark.parametrize(
    ("heading", "layouts"),
    [("#### Every sample layout", SAMPLE_LAYOUTS), ("#### Every control layout", CONTROL_LAYOUTS)],
)
def test_every_layout_is_tabulated(heading, layouts):
    rows = table_after(heading)
    assert [int(r[0]) for r in rows] == list(layouts)
    for row in rows:
        layout = layouts[int(row[0])]
        extras = [] if row[1] == "none" else [x.strip() for x in row[1].split(",")]
        assert extras == [f.name for f in layout.extra_fields]
        assert int(row[2]) == layout.padding


@pytest.mark.parametrize(
    ("heading", "enum"),
    [
        ("### Error codes", ErrorCode),
        ("### Fault codes", FaultCode),
        ("### Sample status flags", SampleStatus),
        ("### Control flags", ControlFlags),
    ],
)
def test_code_tables(heading, enum):
    rows = table_after(heading)
    assert [(int(r[0], 0), r[1]) for r in rows] == [(m.value, m.name) for m in enum]
    assert all(r[2] for r in rows), "every code has a meaning"


def test_message_table():
    rows = table_after("### Messages")
    assert [r[0] for r in rows] == list(MESSAGE_TYPES)
    for msg_type, direction, field_cell, answered in rows:
        cls = MESSAGE_TYPES[msg_type]
        names = [] if field_cell == "none" else [x.strip() for x in field_cell.split(",")]
        assert names == [f.name for f in msgspec.structs.fields(cls)]
        assert direction == ("host -> box" if issubclass(cls, Request) else "box -> host")
        if msg_type in REPLY_TYPES:
            assert answered == f"{REPLY_TYPES[msg_type]}, error"
        else:
            assert answered == "-"


def test_version_and_counters_are_documented():
    assert f"**{PROTOCOL_VERSION[0]}.{PROTOCOL_VERSION[1]}**" in DOC
    counters = re.search(r"`counters` a map with the keys ([^;]+);", DOC).group(1)
    assert re.findall(r"`(\w+)`", counters) == list(COUNTER_NAMES)


def test_hello_reply_device_is_explained():
    """The field notes say what ``device`` is, and that a box may send nil or omit it."""
    note = re.search(r"^- `hello_reply`: (.+?)(?=^- )", DOC, re.S | re.M).group(1)
    note = " ".join(note.split())
    assert "`device` is the name of the device the box drives" in note
    assert "nil" in note and "omit `device`" in note


def test_plant_counters_are_documented():
    from protocol.management import PLANT_COUNTER_NAMES

    keys = re.search(r"`plant` an emulated box's physics, a map with the keys ([^:]+):", DOC)
    assert re.findall(r"`(\w+)`", keys.group(1)) == list(PLANT_COUNTER_NAMES)


def test_management_counters_are_documented():
    from protocol.management import MGMT_COUNTER_NAMES

    keys = re.search(r"`management` a map with the keys ([^;]+);", DOC).group(1)
    assert re.findall(r"`(\w+)`", keys) == list(MGMT_COUNTER_NAMES)


def test_the_mac_construction_is_written_out():
    """The HMAC a third party must compute is in the spec, exactly as the code does it."""
    import hashlib
    import hmac

    from protocol.management import NONCE_BYTES, claim_mac

    section = DOC[DOC.index("### Authenticated ownership") : DOC.index("### Connection limits")]
    text = " ".join(section.split())
    assert "HMAC-SHA256( key = secret, message = bytes.fromhex(nonce) )" in text
    assert f"{NONCE_BYTES} bytes" in text and f"{2 * NONCE_BYTES} lowercase hex digits" in text
    assert "64 lowercase hex digits" in text and "NOT_AUTHORIZED" in text
    assert "hmac.compare_digest" in text
    nonce = "a5" * NONCE_BYTES
    want = hmac.new(b"k", bytes.fromhex(nonce), hashlib.sha256).hexdigest()
    assert claim_mac(b"k", nonce) == want and len(want) == 64


def test_the_connection_limits_are_the_servers_defaults():
    from das_emulator.servers import DEFAULT_MAX_MGMT_CONNECTIONS, DEFAULT_MGMT_IDLE_TIMEOUT_S

    section = DOC[DOC.index("### Connection limits") : DOC.index("### Error codes")]
    text = " ".join(section.split())
    assert f"at most {DEFAULT_MAX_MGMT_CONNECTIONS} connections" in text
    assert f"for {DEFAULT_MGMT_IDLE_TIMEOUT_S:g} s" in text
