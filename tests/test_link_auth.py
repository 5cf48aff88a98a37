"""The link's MAC and key file on the PC's side (runtime_py/pc/link/auth.py):
RFC 4231's HMAC-SHA-256 vectors (the file the C test reads too), the
truncated tag, the key file's mode and contents, ``runtime_py keygen``."""
from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from runtime_py.pc.link import auth as link_auth
from runtime_py.cli.main import main

from test_cli_errors import assert_one_error

REPO = Path(__file__).resolve().parents[1]
VECTORS = REPO / "runtime_c" / "tests" / "board" / "link" / "rfc4231_hmac_sha256.txt"


def _vectors():
    for line in VECTORS.read_text().splitlines():
        if line and not line.startswith("#"):
            section, key, data, mac = line.split()
            yield section, bytes.fromhex(key), bytes.fromhex(data), bytes.fromhex(mac)


def test_rfc4231_vectors():
    cases = list(_vectors())
    assert [c[0] for c in cases] == ["4.2", "4.3", "4.4", "4.5", "4.6", "4.7", "4.8"]
    for section, key, data, mac in cases:
        assert link_auth.hmac_sha256(key, data)[:len(mac)] == mac, section


def test_the_tag_is_the_truncated_hmac_and_any_change_is_refused():
    key = bytes(range(32))
    data = bytes(range(200)) * 3
    mac = link_auth.tag(key, data)
    assert len(mac) == link_auth.TAG_BYTES == 16
    assert link_auth.verify(key, data, mac)
    assert not link_auth.verify(key, data[:-1], mac)
    assert not link_auth.verify(bytes([1]) + key[1:], data, mac)
    for bit in range(0, 8 * len(data), 97):
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert not link_auth.verify(key, bytes(flipped), mac)
    for bit in range(8 * len(mac)):
        bad = bytearray(mac)
        bad[bit // 8] ^= 1 << (bit % 8)
        assert not link_auth.verify(key, data, bytes(bad))
    with pytest.raises(ValueError, match="32 bytes"):
        link_auth.tag(key[:16], data)


def test_a_key_file_is_written_0600_and_read_back(tmp_path):
    path = link_auth.write_key(tmp_path / "cfg" / "link.key")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    text = path.read_text()
    assert len(text) == 65 and text.endswith("\n")
    key = link_auth.read_key(path)
    assert key == bytes.fromhex(text.strip())
    with pytest.raises(link_auth.KeyError_, match="exists"):      # never overwritten silently
        link_auth.write_key(path)
    assert link_auth.read_key(path) == key
    assert link_auth.read_key(link_auth.write_key(path, force=True)) != key   # 2^-256
    assert [p.name for p in path.parent.iterdir()] == ["link.key"]             # no temporary left


@pytest.mark.parametrize("mode, content, why", [
    (0o644, "00" * 32 + "\n", "readable by others"),
    (0o640, "00" * 32 + "\n", "readable by others"),
    (0o600, "00" * 31 + "\n", "not a key"),
    (0o600, "zz" * 32 + "\n", "not a key"),
    (0o600, "00" * 32 + "\n" + "00" * 32 + "\n", "not a key"),
    (0o600, "", "not a key"),
])
def test_a_bad_key_file_is_refused_naming_it(tmp_path, mode, content, why):
    path = tmp_path / "k"
    path.write_text(content)
    os.chmod(path, mode)
    with pytest.raises(link_auth.KeyError_, match=why) as exc:
        link_auth.read_key(path)
    assert str(path) in str(exc.value)


def test_a_missing_key_file_is_refused_naming_it(tmp_path):
    with pytest.raises(link_auth.KeyError_, match="No such file") as exc:
        link_auth.read_key(tmp_path / "none.key")
    assert "none.key" in str(exc.value)


def test_keygen_command(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    assert main(["keygen"]) == 0
    default = tmp_path / "xdg" / "stewart" / "link.key"
    assert link_auth.read_key(default) and str(default) in capsys.readouterr().out
    before = default.read_bytes()
    assert_one_error(capsys, main(["keygen"]), 2, "exists")       # kept, exit 2, one line
    assert default.read_bytes() == before
    assert main(["keygen", str(tmp_path / "other.key")]) == 0
    assert link_auth.read_key(tmp_path / "other.key") != link_auth.read_key(default)
