"""The udev rules file parses as udev rules and sets what the README promises."""

from __future__ import annotations

import re

from conftest import ROOT

RULES = ROOT / "tools" / "99-rads-serial.rules"
# udev(7): KEY[{attribute}] operator "value"; match keys compare (==, !=), assignments set (=, +=, :=)
TOKEN = re.compile(r'^(?P<key>[A-Z]+)(\{(?P<attr>[A-Za-z0-9_/]+)\})?(?P<op>==|!=|\+=|:=|=)"(?P<value>[^"]*)"$')
MATCH_KEYS = {"ACTION", "SUBSYSTEM", "ATTRS", "KERNEL", "DRIVERS"}
ASSIGN_KEYS = {"ATTR", "SYMLINK", "GROUP", "MODE"}


def rules():
    parsed = []
    for number, line in enumerate(RULES.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        tokens = {}
        for token in line.split(", "):
            found = TOKEN.match(token)
            assert found, f"line {number}: {token!r} is not KEY{{attr}}<op>\"value\""
            key, op = found["key"], found["op"]
            assert (key in MATCH_KEYS and op in ("==", "!=")) or (key in ASSIGN_KEYS and op in ("=", "+=")), \
                f"line {number}: {key} with {op}"
            tokens[key + (f"{{{found['attr']}}}" if found["attr"] else "")] = found["value"]
        parsed.append(tokens)
    return parsed


def test_rules_name_the_buses_and_set_the_ftdi_latency_timer():
    by_name = {r["SYMLINK"]: r for r in rules()}
    dxl = by_name["rads_dxl"]
    assert (dxl["ATTRS{idVendor}"], dxl["ATTRS{idProduct}"]) == ("0403", "6014")  # the U2D2's FT232H
    assert dxl["ATTR{device/latency_timer}"] == "1" and dxl["ACTION"] == "add"
    assert by_name["rads_firmware"]["ATTRS{idVendor}"] == "2341"  # Arduino
    for rule in by_name.values():
        assert (rule["GROUP"], rule["MODE"], rule["SUBSYSTEM"]) == ("dialout", "0660", "tty")
