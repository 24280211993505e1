"""coupler setup pieces that need no OpenFOAM: the deb-src entry, the plugin hash, the exchange's checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coupler.errors import CouplerError
from coupler.foam.exchange import FoamExchange
from coupler.foam.setup import _deb_src_text, plugin_sources_hash

DEBIAN_SOURCES = """Types: deb
# http://snapshot.debian.org/archive/debian/20250520T000000Z
URIs: http://deb.debian.org/debian
Suites: bookworm bookworm-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg

Types: deb
URIs: http://deb.debian.org/debian-security
Suites: bookworm-security
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
"""


def test_deb_src_mirrors_each_deb_stanza(tmp_path: Path) -> None:
    src = tmp_path / "debian.sources"
    src.write_text(DEBIAN_SOURCES)
    text = _deb_src_text(src)
    stanzas = [s for s in text.split("\n\n") if s.startswith("Types:")]
    assert len(stanzas) == 2
    assert all(s.splitlines()[0] == "Types: deb-src" for s in stanzas)
    assert "URIs: http://deb.debian.org/debian-security" in stanzas[1]
    assert "Suites: bookworm bookworm-updates" in stanzas[0]
    assert "snapshot" not in text  # comments are not copied


def test_deb_src_refuses_a_file_without_deb(tmp_path: Path) -> None:
    src = tmp_path / "debian.sources"
    src.write_text("Types: deb-src\nURIs: http://x\n")
    with pytest.raises(CouplerError, match="no 'deb' stanza"):
        _deb_src_text(src)


def test_plugin_hash_follows_sources_not_build_outputs(tmp_path: Path) -> None:
    (tmp_path / "Make").mkdir()
    (tmp_path / "Make" / "files").write_text("a.C\nLIB = $(FOAM_USER_LIBBIN)/libx\n")
    (tmp_path / "a.C").write_text("int a;\n")
    first = plugin_sources_hash(tmp_path)
    (tmp_path / "Make" / "linux64GccDPInt32Opt").mkdir()
    (tmp_path / "Make" / "linux64GccDPInt32Opt" / "a.o").write_bytes(b"\0\1")
    (tmp_path / "lnInclude").mkdir()
    (tmp_path / "lnInclude" / "a.C").write_text("int a;\n")
    assert plugin_sources_hash(tmp_path) == first
    (tmp_path / "a.C").write_text("int a = 1;\n")
    assert plugin_sources_hash(tmp_path) != first


def test_exchange_refuses_bad_settings(tmp_path: Path) -> None:
    with pytest.raises(CouplerError, match="unknown transport 'pipe'"):
        FoamExchange("pipe", tmp_path)
    with pytest.raises(CouplerError, match="must be >= 1"):
        FoamExchange("unix", tmp_path, n_ranks=0)
    with pytest.raises(CouplerError, match="timeout: must be > 0"):
        FoamExchange("tcp", tmp_path, timeout=0.0)
    with FoamExchange("tcp", tmp_path) as ex, pytest.raises(CouplerError, match="accept"):
        ex.send_solid(np.zeros(3), np.zeros((3, 3)))


def test_function_object_entry_names_the_endpoint(tmp_path: Path) -> None:
    with FoamExchange("tcp", tmp_path, timeout=7.5) as ex:
        entry = ex.function_object("/x/libcouplerFoam.so", peer_pid=42)
        assert entry["transport"] == "tcp" and 0 < entry["port"] < 65536
        assert entry["timeout"] == 7.5 and entry["peerPid"] == 42
        text = ex.function_object_text("/x/libcouplerFoam.so", peer_pid=42)
        assert f"port {ex.port};" in text and "type couplerExchange;" in text
