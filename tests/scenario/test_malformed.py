"""The malformed-scenario corpus (tests/scenario/malformed/*.toml): every file is rejected with
a ScenarioError that has a problem at exactly the key path its header names, whose message
matches the header's pattern.

Header format (the first comment lines of each file):
    # what is wrong, in words
    # expect: <key path> :: <regular expression>
`(file)` as the key path means a problem with the file as a whole (empty, binary, not TOML).
A zero-byte file expects `(file) :: is empty`.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from phalanx.scenario._load import ScenarioError, load_scenario

CORPUS = Path(__file__).parent / "malformed"
FILES = sorted(CORPUS.glob("*.toml"))
_EXPECT = re.compile(r"^# expect: (?P<path>.*?) :: (?P<pattern>.*)$", re.MULTILINE)


def expectation(path: Path) -> tuple[str, str]:
    raw = path.read_bytes()
    if not raw:
        return "", "is empty"
    match = _EXPECT.search(raw.decode("utf-8", errors="replace"))
    assert match, f"{path.name}: no '# expect: path :: pattern' header"
    key = match["path"].strip()
    return ("" if key == "(file)" else key), match["pattern"].strip()


def test_the_corpus_is_large_enough():
    assert len(FILES) >= 50


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_malformed_file_is_rejected_at_its_key_path(path):
    key, pattern = expectation(path)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    err = info.value
    at_key = [p.message for p in err.problems if p.path == key]
    assert at_key, f"no problem at {key!r}; got:\n{err.render()}"
    assert any(re.search(pattern, m) for m in at_key), (pattern, at_key)
    assert all(line.startswith(f"{path}: ") for line in err.render().splitlines())
