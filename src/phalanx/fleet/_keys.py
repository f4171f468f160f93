"""The fleet's secrets on disk: one 32-byte HMAC key per link (or per sender) in a folder of
its own, and a `keys.toml` manifest that says which file serves which link.

Loading fails closed: a missing folder, manifest or key, a key file others can read (refused
as ssh refuses an unprotected private key), a key of the wrong length or a manifest of another
format is an error naming the file, never a run without authentication.

One key per sender (`per="sender"`) is one secret shared by all followers of a leader: any of
them could then forge that leader's frames to its siblings. One key per link (the default)
does not share a secret between two followers.
"""

from __future__ import annotations

import errno
import hashlib
import os
import secrets
import stat
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import tomli_w

from phalanx.fleet._wire import ROBOT_MAX, WireError

from .._errors import KeyFileError

if TYPE_CHECKING:
    from phalanx.scenario._schema import Scenario

FORMAT = 1  # keys.toml's format version
MANIFEST = "keys.toml"
KEY_SIZE = 32  # [bytes] SHA-256's output: a longer key adds no strength to HMAC-SHA256
FINGERPRINT = 16  # hex digits of SHA-256(secret) in the manifest: identifies, reveals nothing
_MAX_KEY_FILE = 256  # [bytes] read no more than this: a key file is 64 hex digits


def _link_file(leader: int, follower: int) -> str:
    return f"link-{leader}-{follower}.key"


def _sender_file(sender: int) -> str:
    return f"sender-{sender}.key"


def _fingerprint(secret: bytes) -> str:
    return hashlib.sha256(secret).hexdigest()[:FINGERPRINT]


def links_of(scenario: Scenario) -> list[tuple[int, int]]:
    """The scenario's (leader, follower) links, in the order of its edges."""
    links = []
    for k, edge in enumerate(scenario.formation.edges):
        for end in ("leader", "follower"):
            rid = getattr(edge, end)
            if rid > ROBOT_MAX:
                raise WireError(
                    f"formation.edges[{k}].{end}: robot id {rid} does not fit the fleet's wire "
                    f"format (at most {ROBOT_MAX})"
                )
        links.append((int(edge.leader), int(edge.follower)))
    return links


def _checked_links(links: Sequence[tuple[int, int]], what: str) -> list[tuple[int, int]]:
    out = [(int(a), int(b)) for a, b in links]
    if not out:
        raise KeyFileError(f"{what}: no links")
    for a, b in out:
        if not (0 <= a <= ROBOT_MAX and 0 <= b <= ROBOT_MAX) or a == b:
            raise KeyFileError(f"{what}: link {a} -> {b} is not a link between two robots")
    if len(set(out)) != len(out):
        raise KeyFileError(f"{what}: a link listed twice in {out}")
    return out


def _exists(path: Path) -> KeyFileError:
    return KeyFileError(f"{path}: exists; keys are never overwritten (remove it first)")


def _write_new(path: Path, text: str, mode: int) -> None:
    """Create `path` (never replace one) with `mode` from the start: no moment others can read."""
    try:
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, mode)
    except FileExistsError:
        raise _exists(path) from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot be created ({exc.strerror})") from None
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(text)


def write_keys(
    directory: str | os.PathLike[str],
    links: Sequence[tuple[int, int]] | Scenario,
    per: Literal["link", "sender"] = "link",
    scenario_name: str = "",
) -> list[Path]:
    """Write a fresh secret per link (or per sender) and the manifest into `directory`
    (created 0700); every file is made 0600 and none already there is replaced. `links`: the
    (leader, follower) pairs, or a Scenario (its formation's edges). Returns the key files,
    then the manifest."""
    if not isinstance(links, Sequence):
        scenario_name = scenario_name or links.name
        links = links_of(links)
    folder = Path(directory)
    links = _checked_links(links, str(folder))
    if per not in ("link", "sender"):
        raise KeyFileError(f"{folder}: keys are per 'link' or per 'sender', not {per!r}")
    try:
        made = not folder.exists()
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        if made:
            folder.chmod(0o700)  # mkdir's mode is masked by the umask
        elif not folder.is_dir() or folder.stat().st_mode & 0o077:
            raise KeyFileError(
                f"{folder}: not a folder of mode 700 (group or others can access it); "
                "name a new folder or chmod 700 it"
            )
    except OSError as exc:
        raise KeyFileError(f"{folder}: cannot be made a keys folder ({exc.strerror})") from None

    file_of = {(a, b): _link_file(a, b) if per == "link" else _sender_file(a) for a, b in links}
    names = list(dict.fromkeys(file_of.values()))
    for name in [*names, MANIFEST]:  # refuse before writing any, so nothing is left half done
        if (folder / name).exists():
            raise _exists(folder / name)
    secret_of = {name: secrets.token_bytes(KEY_SIZE) for name in names}
    manifest = {
        "format": FORMAT,
        "scenario": scenario_name,
        "per": per,
        "keys": [{"file": name, "sha256": _fingerprint(secret_of[name])} for name in names],
        "links": [{"leader": a, "follower": b, "key": file_of[(a, b)]} for a, b in links],
    }
    written: list[Path] = []
    try:
        for name in names:
            _write_new(folder / name, secret_of[name].hex() + "\n", 0o600)
            written.append(folder / name)
        _write_new(folder / MANIFEST, tomli_w.dumps(manifest), 0o600)
        written.append(folder / MANIFEST)
    except BaseException:
        for path in written:  # a race lost to another writer: leave the folder as it was
            path.unlink(missing_ok=True)
        raise
    return written


def _manifest(folder: Path) -> dict[tuple[int, int], tuple[str, str]]:
    """(leader, follower) -> (its key file, that key's fingerprint), from a manifest of this
    format."""
    path = folder / MANIFEST
    if not folder.is_dir():
        raise KeyFileError(f"{folder}: no keys folder there (write the fleet's keys first)")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise KeyFileError(f"{path}: no keys manifest (write the fleet's keys first)") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise KeyFileError(f"{path}: not a readable keys manifest ({exc})") from None
    if data.get("format") != FORMAT:
        raise KeyFileError(
            f"{path}: format {data.get('format')!r}, this phalanx reads format {FORMAT} "
            "(write the keys anew)"
        )
    try:
        files = {str(k["file"]): str(k["sha256"]) for k in data["keys"]}
        links = {(int(e["leader"]), int(e["follower"])): str(e["key"]) for e in data["links"]}
    except (KeyError, TypeError, ValueError) as exc:
        raise KeyFileError(f"{path}: not a keys manifest (keys or links: {exc!r})") from None
    for name in links.values():
        if name not in files or Path(name).name != name:
            raise KeyFileError(f"{path}: links name {name!r}, which is not one of its keys")
    return {link: (name, files[name]) for link, name in links.items()}


def _read_key(path: Path, fingerprint: str) -> bytes:
    """The secret in `path`, refused unless it is a regular file of this user that no one else
    can read or write, holding exactly 32 bytes in hex, that the manifest's fingerprint names."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except FileNotFoundError:
        raise KeyFileError(f"{path}: missing (the manifest lists it)") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # O_NOFOLLOW: write_keys never makes a link
            raise KeyFileError(f"{path}: a symbolic link, not the key file itself") from None
        raise KeyFileError(f"{path}: cannot be opened ({exc.strerror})") from None
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(f.fileno())  # of the file opened: no swap between check and read
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f"{path}: not a regular file")
        if st.st_uid != os.getuid():
            raise KeyFileError(f"{path}: owned by another user (uid {st.st_uid})")
        if st.st_mode & 0o077:
            raise KeyFileError(
                f"{path}: group or others can access it (mode {stat.S_IMODE(st.st_mode):o}); "
                f"a key must be private: chmod 600 {path}"
            )
        raw = f.read(_MAX_KEY_FILE + 1)
    try:
        text = raw.decode("ascii").strip()
        secret = bytes.fromhex(text)
    except ValueError:  # UnicodeDecodeError is one
        raise KeyFileError(f"{path}: not a key in hex digits") from None
    if len(secret) != KEY_SIZE:
        raise KeyFileError(f"{path}: a key of {len(secret)} bytes, not {KEY_SIZE}")
    if _fingerprint(secret) != fingerprint:
        raise KeyFileError(f"{path}: not the key the manifest names (its SHA-256 differs)")
    return secret


def load_keys(
    directory: str | os.PathLike[str], links: Sequence[tuple[int, int]]
) -> dict[tuple[int, int], bytes]:
    """The secret of every link in `links` (leader, follower) from `directory`, which
    write_keys made; a KeyFileError naming the file for anything missing or unsafe."""
    folder = Path(directory)
    links = _checked_links(links, str(folder))
    entries = _manifest(folder)
    keys: dict[tuple[int, int], bytes] = {}
    read: dict[str, bytes] = {}  # a sender's key serves several links: read it once
    for a, b in links:
        if (a, b) not in entries:
            raise KeyFileError(f"{folder / MANIFEST}: no key for the link {a} -> {b}")
        name, fingerprint = entries[(a, b)]
        if name not in read:
            read[name] = _read_key(folder / name, fingerprint)
        keys[(a, b)] = read[name]
    return keys
