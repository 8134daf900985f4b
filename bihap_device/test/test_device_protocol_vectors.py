"""The committed protocol test vectors (bihap_device/test/data/protocol_vectors.json, the firmware
authors' contract, described in bihap_device/PROTOCOL.md): (a) the generator reproduces the file
byte for byte; (b) every valid vector decodes to its values (and re-encodes to its bytes), every
invalid one is rejected for the reason it names and counted where it says."""

import importlib.util
import json
import math
from pathlib import Path

import pytest
from cobs import cobs

from bihap_device import protocol as p
from bihap_device.session import Session, device_proof, host_proof, session_key

HERE = Path(__file__).resolve().parent
VECTORS = HERE / "data" / "protocol_vectors.json"
SCRIPT = HERE.parent / "scripts" / "make_protocol_vectors.py"
DATA = json.loads(VECTORS.read_text(encoding="utf-8"))


def _generator():
    spec = importlib.util.spec_from_file_location("make_protocol_vectors", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_generator_reproduces_the_committed_file_byte_for_byte():
    assert _generator().render() == VECTORS.read_text(encoding="utf-8")


def test_the_file_covers_every_message_type_and_every_rejection_reason():
    assert {v["type"] for v in DATA["valid"]} == {cls.__name__ for cls in p.MESSAGE_TYPES.values()}
    assert any("mac" in v for v in DATA["valid"])
    reasons = {v["reason"] for v in DATA["invalid"]}
    assert {"CorruptFrame", "TruncatedFrame", "BadLength", "UnknownType", "BadVersion", "InvalidValue",
            "BadMac"} <= reasons


def _expected(cls, fields):
    out = {}
    for name, value in fields.items():
        current = getattr(cls(), name)
        out[name] = bytes.fromhex(value) if isinstance(current, bytes) else value
    return out


@pytest.mark.parametrize("vec", DATA["valid"], ids=lambda v: v["name"])
def test_valid_vector_decodes_to_its_values_and_encodes_to_its_bytes(vec):
    wire = bytes.fromhex(vec["wire"])
    assert wire.endswith(b"\x00") and b"\x00" not in wire[:-1]
    assert cobs.decode(wire[:-1]).hex() == vec["body"]
    msg = p.decode_frame(wire)
    cls = p.MESSAGE_TYPES[vec["type_id"]]
    assert type(msg) is cls and cls.__name__ == vec["type"]
    assert (msg.seq, msg.stamp_us) == (vec["seq"], vec["stamp_us"])
    expected = _expected(cls, vec["fields"])
    for name, value in expected.items():
        got = getattr(msg, name)
        assert got == value or (isinstance(value, float) and math.isnan(value) and math.isnan(got)), name
    # the stream decoder agrees, in one-byte chunks too
    dec = p.StreamDecoder()
    out = [m for b in wire for m in dec.feed(bytes([b]))]
    assert out == [msg] and dec.stats.frames == 1 and dec.stats.dropped == 0
    # encoding the values gives the same bytes (with the session key for MAC-carrying frames)
    rebuilt = cls(seq=vec["seq"], stamp_us=vec["stamp_us"], **expected)
    if "mac" in vec:
        skey = bytes.fromhex(DATA["handshake"]["session_key"])
        assert msg.tag.counter == vec["mac"]["counter"] and msg.tag.mac.hex() == vec["mac"]["mac"]
        assert p.frame_mac(skey, msg.tag.signed) == msg.tag.mac
        assert Session("cube-01", skey).check(msg) is None
        assert p.encode(rebuilt, mac_key=skey, counter=vec["mac"]["counter"]).hex() == vec["wire"]
    else:
        assert msg.tag is None
        assert p.encode(rebuilt).hex() == vec["wire"]


@pytest.mark.parametrize("vec", DATA["invalid"], ids=lambda v: v["name"])
def test_invalid_vector_is_rejected_for_its_reason_and_counted(vec):
    wire = bytes.fromhex(vec["wire"])
    dec = p.StreamDecoder()
    if vec["reason"] == "BadMac":
        msg = p.decode_frame(wire)  # the frame itself is well formed ...
        skey = bytes.fromhex(DATA["handshake"]["session_key"])
        assert Session("cube-01", skey).check(msg) == "bad MAC"  # ... the MAC is not
        return
    with pytest.raises(getattr(p, vec["reason"])) as info:
        p.decode_frame(wire)
    assert type(info.value).__name__ == vec["reason"]
    assert dec.feed(wire) == []
    assert getattr(dec.stats, vec["counter"]) == 1 and dec.stats.dropped == 1 and dec.stats.frames == 0
    # the decoder resynchronises: a good frame right after is decoded
    good = p.encode(p.Ping(seq=9, nonce=1))
    assert [m.seq for m in dec.feed(good)] == [9]


def test_handshake_vectors_are_what_the_session_layer_computes():
    h = DATA["handshake"]
    key, nonce, challenge, did = (bytes.fromhex(h[k]) for k in ("key", "host_nonce", "challenge", "device_id"))
    assert device_proof(key, nonce, challenge, did).hex() == h["device_proof"]
    assert host_proof(key, challenge, nonce, did).hex() == h["host_proof"]
    assert session_key(key, nonce, challenge, did).hex() == h["session_key"]
    assert int(DATA["crc32c"]["check"], 16) == p.crc32c(DATA["crc32c"]["check_input"].encode())


def test_protocol_md_names_every_type_with_its_sizes():
    """PROTOCOL.md's message headings ('### 0x01 `ImuSample` ... payload 41 B, body 57 B') match the code."""
    import re

    text = (HERE.parent / "PROTOCOL.md").read_text(encoding="utf-8")
    found = {}
    for m in re.finditer(r"^### 0x([0-9A-F]{2}) `(\w+)` .* payload (\d+) B, body (\d+) B", text, re.M):
        found[int(m.group(1), 16)] = (m.group(2), int(m.group(3)), int(m.group(4)))
    want = {cls.TYPE: (cls.__name__, cls.FORMAT.size, cls.FORMAT.size + 16) for cls in p.MESSAGE_TYPES.values()}
    assert found == want
    assert f"{p.MAX_BODY_LEN} bytes" in text and f"{p.MAX_ENCODED_LEN} bytes" in text
