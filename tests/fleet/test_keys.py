"""The fleet's keys on disk (fleet/_keys.py): written and loaded back, 0600 files in a 0700
folder, the manifest without a secret in it, and every refusal of load_keys (fail closed) a
KeyFileError naming the file."""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path

import pytest

import phalanx as px
from phalanx.fleet._keys import MANIFEST, KeyFileError, links_of, load_keys, write_keys
from phalanx.fleet._wire import WireError

LINKS = [(0, 1), (1, 2), (0, 3)]


def mode(path: Path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture
def keys_dir(tmp_path) -> Path:
    folder = tmp_path / "run" / "keys"
    write_keys(folder, LINKS, scenario_name="three")
    return folder


def test_write_and_load_per_link(tmp_path):
    folder = tmp_path / "keys"
    written = write_keys(folder, LINKS, scenario_name="three")
    assert [p.name for p in written] == [
        "link-0-1.key",
        "link-1-2.key",
        "link-0-3.key",
        MANIFEST,
    ]
    assert mode(folder) == 0o700
    assert all(mode(p) == 0o600 for p in written)
    keys = load_keys(folder, LINKS)
    assert list(keys) == LINKS
    assert all(len(k) == 32 for k in keys.values()) and len(set(keys.values())) == 3
    assert keys[(1, 2)] == bytes.fromhex((folder / "link-1-2.key").read_text())


def test_write_and_load_per_sender(tmp_path):
    written = write_keys(tmp_path / "keys", LINKS, per="sender")
    assert [p.name for p in written] == ["sender-0.key", "sender-1.key", MANIFEST]
    keys = load_keys(tmp_path / "keys", LINKS)
    assert keys[(0, 1)] == keys[(0, 3)] != keys[(1, 2)]


def test_a_subset_of_the_links_loads(keys_dir):
    assert list(load_keys(keys_dir, [(0, 3)])) == [(0, 3)]


def test_the_manifest_names_the_keys_and_holds_no_secret(keys_dir):
    text = (keys_dir / MANIFEST).read_text()
    manifest = tomllib.loads(text)
    assert manifest["format"] == 1 and manifest["scenario"] == "three"
    assert manifest["per"] == "link"
    assert [(e["leader"], e["follower"]) for e in manifest["links"]] == LINKS
    assert [k["file"] for k in manifest["keys"]] == [e["key"] for e in manifest["links"]]
    assert all(len(k["sha256"]) == 16 for k in manifest["keys"])
    for secret in load_keys(keys_dir, LINKS).values():
        assert secret.hex() not in text and secret.hex()[:16] not in text


def test_the_folder_is_0700_under_a_loose_umask(tmp_path):
    old = os.umask(0o002)
    try:
        written = write_keys(tmp_path / "a" / "keys", LINKS)
    finally:
        os.umask(old)
    assert mode(tmp_path / "a" / "keys") == 0o700
    assert all(mode(p) == 0o600 for p in written)


def test_links_of_a_scenario():
    scn = px.load_scenario("paper-sine")
    assert links_of(scn) == [(e.leader, e.follower) for e in scn.formation.edges]
    assert all(isinstance(a, int) and isinstance(b, int) for a, b in links_of(scn))


def test_links_of_refuses_ids_the_wire_cannot_hold():
    scn = px.load_scenario("paper-sine")
    edges = [e.model_copy(update={"follower": 70_000}) for e in scn.formation.edges[:1]]
    big = scn.model_copy(update={"formation": scn.formation.model_copy(update={"edges": edges})})
    with pytest.raises(WireError, match=r"formation.edges\[0\].follower: robot id 70000"):
        links_of(big)


# --- refusals -----------------------------------------------------------------------------


def test_an_existing_key_is_never_overwritten(keys_dir):
    before = (keys_dir / "link-0-1.key").read_bytes()
    with pytest.raises(KeyFileError, match=r"link-0-1\.key: exists"):
        write_keys(keys_dir, LINKS)
    assert (keys_dir / "link-0-1.key").read_bytes() == before


def test_an_existing_manifest_is_never_overwritten(tmp_path):
    folder = tmp_path / "keys"
    folder.mkdir(mode=0o700)
    (folder / MANIFEST).write_text("format = 1\n")
    with pytest.raises(KeyFileError, match=r"keys\.toml: exists"):
        write_keys(folder, LINKS)
    assert sorted(p.name for p in folder.iterdir()) == [MANIFEST]  # no key written


def test_a_folder_others_can_read_is_refused_for_writing(tmp_path):
    folder = tmp_path / "shared"
    folder.mkdir()
    folder.chmod(0o755)
    with pytest.raises(KeyFileError, match=r"shared: not a folder of mode 700"):
        write_keys(folder, LINKS)


@pytest.mark.parametrize("links", [[], [(1, 1)], [(0, 1), (0, 1)], [(0, 0xFFFF)]])
def test_links_that_are_not_links_are_refused(tmp_path, links):
    with pytest.raises(KeyFileError, match="link"):
        write_keys(tmp_path / "keys", links)


def test_no_folder(tmp_path):
    with pytest.raises(KeyFileError, match=r"nowhere: no keys folder"):
        load_keys(tmp_path / "nowhere", LINKS)


def test_no_manifest(keys_dir):
    (keys_dir / MANIFEST).unlink()
    with pytest.raises(KeyFileError, match=r"keys\.toml: no keys manifest"):
        load_keys(keys_dir, LINKS)


def test_a_link_without_a_key(keys_dir):
    with pytest.raises(KeyFileError, match=r"keys\.toml: no key for the link 3 -> 4"):
        load_keys(keys_dir, [*LINKS, (3, 4)])


def test_a_missing_key_file(keys_dir):
    (keys_dir / "link-1-2.key").unlink()
    with pytest.raises(KeyFileError, match=r"link-1-2\.key: missing"):
        load_keys(keys_dir, LINKS)


@pytest.mark.parametrize("loose", [0o640, 0o604, 0o620, 0o660, 0o644])
def test_a_key_others_can_access_is_refused(keys_dir, loose):
    (keys_dir / "link-0-3.key").chmod(loose)
    with pytest.raises(KeyFileError, match=rf"link-0-3\.key: group or others.*{loose:o}"):
        load_keys(keys_dir, LINKS)


@pytest.mark.parametrize(
    "content, problem",
    [
        ("zz" * 32, "not a key in hex digits"),
        ("ab" * 31, "a key of 31 bytes, not 32"),
        ("ab" * 33, "a key of 33 bytes, not 32"),
        ("", "a key of 0 bytes, not 32"),
        ("é" * 64, "not a key in hex digits"),
        ("ab" * 32, "not the key the manifest names"),
    ],
)
def test_a_bad_key_file_is_refused(keys_dir, content, problem):
    path = keys_dir / "link-1-2.key"
    path.write_text(content, encoding="utf-8")
    with pytest.raises(KeyFileError, match=rf"link-1-2\.key: {problem}"):
        load_keys(keys_dir, LINKS)


def test_a_key_that_is_a_link_is_refused(keys_dir):
    path = keys_dir / "link-0-1.key"
    target = keys_dir.parent / "elsewhere.key"
    path.rename(target)
    path.symlink_to(target)
    with pytest.raises(KeyFileError, match=r"link-0-1\.key: a symbolic link"):
        load_keys(keys_dir, LINKS)


@pytest.mark.parametrize(
    "text, problem",
    [
        ("format = 2\n", "format 2, this phalanx reads format 1"),
        ('per = "link"\n', "format None"),
        ("format = 1\n", "not a keys manifest"),
        ("format = [\n", "not a readable keys manifest"),
    ],
)
def test_a_manifest_of_another_format_is_refused(keys_dir, text, problem):
    (keys_dir / MANIFEST).write_text(text)
    with pytest.raises(KeyFileError, match=rf"keys\.toml: {problem}"):
        load_keys(keys_dir, LINKS)


def test_a_manifest_naming_a_file_outside_its_keys_is_refused(keys_dir):
    path = keys_dir / MANIFEST
    path.write_text(path.read_text().replace('key = "link-0-1.key"', 'key = "../x.key"'))
    with pytest.raises(KeyFileError, match=r"keys\.toml: links name '\.\./x\.key'"):
        load_keys(keys_dir, LINKS)


def test_errors_are_one_line(keys_dir):
    (keys_dir / "link-0-1.key").chmod(0o644)
    with pytest.raises(KeyFileError) as info:
        load_keys(keys_dir, LINKS)
    assert "\n" not in str(info.value) and info.value.exit_code == 2
