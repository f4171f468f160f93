"""Scenario files: bundled scenarios, round trips, `--set` overrides, angles and error messages.

Every bad input must give a ScenarioError whose rendered text names the file and the exact key
path of the problem (never a pydantic dump or a traceback).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from phalanx.scenario._build import build
from phalanx.scenario._load import (
    ScenarioError,
    apply_overrides,
    bundled_dir,
    bundled_names,
    load_scenario,
    parse_override,
    scenario_to_toml,
    validate_scenario,
)
from phalanx.scenario._schema import Scenario

BUNDLED = ("paper-sine", "paper-impulse")


def bundled_text(name: str = "paper-sine") -> str:
    return (bundled_dir() / f"{name}.toml").read_text()


def edited(tmp_path: Path, *replacements: tuple[str, str], name: str = "bad.toml") -> Path:
    """paper-sine.toml with each `old` (which must occur exactly once) replaced by `new`."""
    text = bundled_text()
    for old, new in replacements:
        assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times"
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


def load_error(source: str | Path, overrides: list[str] | None = None) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(source), overrides)
    return info.value


def assert_problem(err: ScenarioError, source: str | Path, path: str, *fragments: str) -> None:
    """One of the problems sits at `path` exactly, and its rendered line names the file."""
    at_path = [p for p in err.problems if p.path == path]
    assert at_path, f"no problem at {path!r}; got {err.problems}"
    rendered = err.render().splitlines()
    lines = [line for line in rendered if line.startswith(f"{source}: {path}: ")]
    assert lines, f"no line '{source}: {path}: ...' in\n{err.render()}"
    for fragment in fragments:
        assert any(fragment in line for line in lines), (fragment, lines)
    assert "Traceback" not in err.render()


# --------------------------------------------------------------------- bundled scenarios
def test_both_paper_scenarios_are_bundled():
    assert set(BUNDLED) <= set(bundled_names())


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenario_loads_and_builds(name):
    scn = load_scenario(name)
    assert isinstance(scn, Scenario)
    assert scn.name == name
    assert [r.id for r in scn.robots] == [0, 1, 2, 3, 4]
    assert scn.leader.robot == 0
    assert scn.parent_of() == {1: 0, 2: 0, 3: 1, 4: 2}
    built = build(scn)
    assert built.robot_ids == (0, 1, 2, 3, 4)
    assert built.follower_ids == (1, 2, 3, 4)
    assert built.t_final == 80.0
    assert built.sample_rate == 100.0
    assert built.loop.follower_poses(built.y0).shape == (4, 3)


@pytest.mark.parametrize("name", BUNDLED)
def test_round_trip_through_toml_gives_an_equal_model(name, tmp_path):
    scn = load_scenario(name)
    path = tmp_path / "round-trip.toml"
    path.write_text(scenario_to_toml(scn))
    again = load_scenario(str(path))
    assert again == scn
    # and a second trip is a fixed point of the text as well
    assert scenario_to_toml(again) == scenario_to_toml(scn)


def test_round_trip_keeps_overrides(tmp_path):
    scn = load_scenario(
        "paper-impulse", ["sim.t_final=2.5", "formation.edges[3].l_d=1.25", "sim.solver=rk4"]
    )
    path = tmp_path / "s.toml"
    path.write_text(scenario_to_toml(scn))
    again = load_scenario(str(path))
    assert again == scn
    assert again.sim.t_final == 2.5
    assert again.formation.edges[3].l_d == 1.25
    assert again.sim.solver == "rk4"


def test_bundled_text_loads_from_a_copied_file(tmp_path):
    path = tmp_path / "copy.toml"
    path.write_text(bundled_text("paper-impulse"))
    assert load_scenario(str(path)) == load_scenario("paper-impulse")


# --------------------------------------------------------------------- --set overrides
@pytest.mark.parametrize(
    ("text", "key", "value"),
    [
        ("sim.t_final=20", "sim.t_final", 20),
        ("controller.k1=2.5", "controller.k1", 2.5),
        ("sim.rtol=1e-9", "sim.rtol", 1e-9),
        ("sim.t_final = 3 ", "sim.t_final", 3),
        ("name='my run'", "name", "my run"),
        ('name="quoted"', "name", "quoted"),
        ("robots[0].pose=[1, 2.5, 'pi/4']", "robots[0].pose", [1, 2.5, "pi/4"]),
        ("controller.filter_time=[0.02, 0.03]", "controller.filter_time", [0.02, 0.03]),
        ("controller.attack_compensation=false", "controller.attack_compensation", False),
        ("sim.solver=rk4", "sim.solver", "rk4"),  # bare word: a string
        ("formation.psi_d=pi/4", "formation.psi_d", "pi/4"),  # bare word: a string
        ("formation.edges[0].l_d=2.5", "formation.edges[0].l_d", 2.5),
        ("description=a=b", "description", "a=b"),  # only the first '=' splits
    ],
)
def test_parse_override(text, key, value):
    got_key, got_value = parse_override(text)
    assert got_key == key
    assert got_value == value
    assert type(got_value) is type(value)


@pytest.mark.parametrize("text", ["controller.k1", "=1", "a[x]=1", "a[0=1", "a[-1]=2"])
def test_parse_override_rejects_malformed_text(text):
    with pytest.raises(ValueError):
        parse_override(text)


def test_parse_override_rejects_empty_key_segment():
    with pytest.raises(ValueError):
        parse_override("sim..t_final=1")


def test_apply_overrides_sets_nested_and_indexed_values():
    data = {"sim": {"t_final": 80.0}, "formation": {"edges": [{"leader": 0}, {"leader": 1}]}}
    out = apply_overrides(
        data,
        [
            ("sim.t_final", 1.5),
            ("formation.edges[1].l_d", 2.0),
            ("controller.k1", 7.0),  # a table that does not exist yet is created
        ],
    )
    assert out["sim"]["t_final"] == 1.5
    assert out["formation"]["edges"][1] == {"leader": 1, "l_d": 2.0}
    assert out["formation"]["edges"][0] == {"leader": 0}
    assert out["controller"] == {"k1": 7.0}


def test_apply_overrides_replaces_a_list_element():
    data = {"robots": [{"pose": [0.0, 0.0, 0.0]}]}
    apply_overrides(data, [("robots[0].pose[2]", "pi/2")])
    assert data["robots"][0]["pose"] == [0.0, 0.0, "pi/2"]


@pytest.mark.parametrize("key", ["formation.edges[9].l_d", "robots[0].pose[3]", "attacks[6]"])
def test_apply_overrides_index_out_of_range(key):
    data = tomllib.loads(bundled_text())
    with pytest.raises(ValueError, match=r"out of range"):
        apply_overrides(data, [(key, 1.0)])


def test_apply_overrides_into_a_scalar_is_an_error():
    data = {"sim": {"t_final": 1.0}}
    with pytest.raises(ValueError, match="not inside a table"):
        apply_overrides(data, [("sim.t_final.x", 1.0)])


def test_load_scenario_applies_overrides():
    scn = load_scenario(
        "paper-sine",
        [
            "sim.t_final=20",
            "controller.k1=10",
            "formation.edges[0].l_d=2.5",
            "sim.solver=rk4",
            "name=custom",
            "robots[0].pose=[1, 2, 'pi/2']",
            "robots[1].params.m_b=40",
        ],
    )
    assert scn.sim.t_final == 20.0
    assert scn.controller.k1 == 10.0
    assert scn.formation.edges[0].l_d == 2.5
    assert scn.formation.edges[1].l_d is None  # other edges keep the formation default
    assert scn.sim.solver == "rk4"
    assert scn.name == "custom"
    assert scn.robots[0].pose == [1.0, 2.0, math.pi / 2]
    assert scn.robots[1].params.m_b == 40.0
    built = build(scn)
    assert float(built.loop.reference.l_d[0]) == 2.5
    assert float(built.loop.reference.l_d[1]) == 3.0
    assert float(built.loop.true_params().m_b[0]) == 40.0
    assert float(built.loop.true_params().m_b[1]) == 30.0


def test_load_scenario_out_of_range_index_is_a_scenario_error():
    err = load_error("paper-sine", ["formation.edges[9].l_d=1.0"])
    text = err.render()
    assert text.startswith("paper-sine: ")
    assert "formation.edges[9].l_d" in text
    assert "out of range" in text


def test_load_scenario_malformed_override_is_a_scenario_error():
    err = load_error("paper-sine", ["controller.k1"])
    assert "paper-sine" in err.render()
    assert "key=value" in err.render()


# --------------------------------------------------------------------- angles
@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("pi/4", math.pi / 4),
        ("-pi/2", -math.pi / 2),
        ("3*pi/4", 3 * math.pi / 4),
        ("0.5pi", 0.5 * math.pi),
        ("pi", math.pi),
        ("-pi", -math.pi),
        ("+pi/6", math.pi / 6),
        ("2 * pi / 3", 2 * math.pi / 3),
        ("1.5*pi", 1.5 * math.pi),
    ],
)
def test_angles_as_multiples_of_pi(text, value):
    scn = load_scenario("paper-sine", [f"robots[0].pose[2]={text}", f"formation.psi_d='{text}'"])
    assert scn.robots[0].pose[2] == pytest.approx(value, rel=1e-15, abs=0)
    assert scn.formation.psi_d == pytest.approx(value, rel=1e-15, abs=0)


def test_bundled_angles_are_parsed():
    scn = load_scenario("paper-sine")
    assert scn.robots[0].pose[2] == pytest.approx(math.pi / 4)
    assert scn.robots[1].pose[2] == pytest.approx(math.pi / 2)
    assert [e.psi_d for e in scn.formation.edges] == pytest.approx(
        [math.pi / 4, -math.pi / 4, math.pi / 4, -math.pi / 4]
    )


@pytest.mark.parametrize(
    ("text", "fragment"),
    [("pi/x", "multiple of pi"), ("tau", "multiple of pi"), ("pi/0", "division by zero")],
)
def test_bad_angles(text, fragment, tmp_path):
    path = edited(tmp_path, ('pose = [0.0, 0.0, "pi/4"]', f'pose = [0.0, 0.0, "{text}"]'))
    assert_problem(load_error(path), path, "robots[0].pose[2]", fragment)


# --------------------------------------------------------------------- bad files
BAD_EDITS = [
    # (id, replacements, expected key path, message fragments)
    (
        "misspelled key",
        [("t_final = 80.0", "t_finl = 80.0")],
        "sim.t_finl",
        ["unknown key 't_finl'", "did you mean 't_final'"],
    ),
    ("wrong type", [("k1 = 5.0", 'k1 = "five"')], "controller.k1", ["valid number", "five"]),
    ("bool for number", [("k1 = 5.0", "k1 = true")], "controller.k1", ["valid number"]),
    (
        "pose too short",
        [('pose = [0.0, 0.0, "pi/4"]', "pose = [0.0, 0.0]")],
        "robots[0].pose",
        ["at least 3"],
    ),
    (
        "pose too long",
        [('pose = [0.0, 0.0, "pi/4"]', "pose = [0.0, 0.0, 0.0, 1.0]")],
        "robots[0].pose",
        ["at most 3"],
    ),
    (
        "two leaders",
        [("leader = 0\nfollower = 2", "leader = 0\nfollower = 1")],
        "formation.edges[1].follower",
        ["robot 1 has two leaders", "exactly one"],
    ),
    (
        "cycle",
        [("leader = 0\nfollower = 1", "leader = 3\nfollower = 1")],
        "formation.edges",
        ["cycle", "1 -> 3 -> 1"],
    ),
    (
        "follows itself",
        [("leader = 0\nfollower = 1", "leader = 1\nfollower = 1")],
        "formation.edges[0]",
        ["robot 1 follows itself"],
    ),
    (
        "unknown robot in edge",
        [("leader = 2\nfollower = 4", "leader = 9\nfollower = 4")],
        "formation.edges[3].leader",
        ["unknown robot id 9"],
    ),
    (
        "unknown follower in edge",
        [("leader = 2\nfollower = 4", "leader = 2\nfollower = 7")],
        "formation.edges[3].follower",
        ["unknown robot id 7"],
    ),
    (
        "attack on a missing link",
        [('transmitter = 0\nfield = "v"', 'transmitter = 0\nreceiver = 3\nfield = "v"')],
        "attacks[0]",
        ["no link 0 -> 3"],
    ),
    (
        "attack from a robot that leads nobody",
        [('transmitter = 2\nfield = "omega"', 'transmitter = 3\nfield = "omega"')],
        "attacks[5].transmitter",
        ["robot 3 leads no follower"],
    ),
    (
        "unknown leader robot",
        [("robot = 0", "robot = 8")],
        "leader.robot",
        ["unknown robot id 8"],
    ),
    ("nan t_final", [("t_final = 80.0", "t_final = nan")], "sim.t_final", ["finite"]),
    ("inf t_final", [("t_final = 80.0", "t_final = inf")], "sim.t_final", ["finite"]),
    ("inf gain", [("k2 = 5.0", "k2 = inf")], "controller.k2", ["finite"]),
    ("-inf mass", [("m_w = 1.0", "m_w = -inf")], "robot_params.m_w", ["finite"]),
    (
        "nan in pose",
        [("pose = [-3.0, -3.0, ", "pose = [nan, -3.0, ")],
        "robots[1].pose[0]",
        ["finite"],
    ),
    (
        "nan signal value",
        [("value = 0.5", "value = nan")],
        "leader.v[1].value",
        ["finite"],
    ),
    ("zero body mass", [("m_b = 30.0", "m_b = 0.0")], "robot_params.m_b", ["greater than 0"]),
    ("negative wheel mass", [("m_w = 1.0", "m_w = -1.0")], "robot_params.m_w", ["greater than 0"]),
    ("zero wheel radius", [("r = 0.15", "r = 0.0")], "robot_params.r", ["greater than 0"]),
    (
        "zero sensor offset",
        [("sensor_offset = 0.3", "sensor_offset = 0.0")],
        "formation.sensor_offset",
        ["greater than 0"],
    ),
    (
        "negative edge sensor offset",
        [("follower = 3\n", "follower = 3\nsensor_offset = -0.1\n")],
        "formation.edges[2].sensor_offset",
        ["greater than 0"],
    ),
    ("zero l_d", [("l_d = 3.0", "l_d = 0.0")], "formation.l_d", ["greater than 0"]),
    (
        "negative edge l_d",
        [("follower = 4\n", "follower = 4\nl_d = -2.0\n")],
        "formation.edges[3].l_d",
        ["greater than 0"],
    ),
    ("zero t_final", [("t_final = 80.0", "t_final = 0.0")], "sim.t_final", ["greater than 0"]),
    ("negative t_final", [("t_final = 80.0", "t_final = -1.0")], "sim.t_final", ["greater than 0"]),
    (
        "unknown solver",
        [('solver = "tsit5"', 'solver = "rk45"')],
        "sim.solver",
        ["'tsit5'", "rk45"],
    ),
    (
        "unknown signal kind",
        [('kind = "sine", amplitude = 1.0', 'kind = "square", amplitude = 1.0', 1)],
        "attacks[0].signal",
        ["unknown kind 'square'"],
    ),
    (
        "unknown key in signal",
        [("value = 0.5", "value = 0.5, amplitud = 1.0")],
        "leader.v[1].amplitud",
        ["unknown key 'amplitud'"],
    ),
    (
        "duplicate robot id",
        [("id = 4", "id = 3")],
        "robots[4].id",
        ["duplicate robot id 3"],
    ),
]


def _apply(text: str, replacements) -> str:
    for rep in replacements:
        old, new, *count = rep
        if count:
            assert old in text
            text = text.replace(old, new, count[0])
        else:
            assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times"
            text = text.replace(old, new)
    return text


@pytest.mark.parametrize(
    ("replacements", "key_path", "fragments"),
    [pytest.param(r, k, f, id=i) for i, r, k, f in BAD_EDITS],
)
def test_bad_file_names_file_and_key_path(replacements, key_path, fragments, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(_apply(bundled_text(), replacements))
    assert_problem(load_error(path), path, key_path, *fragments)


@pytest.mark.parametrize(
    ("override", "key_path", "fragment"),
    [
        ("sim.t_finl=0.5", "sim.t_finl", "did you mean 't_final'"),
        ("controller.k1=abc", "controller.k1", "valid number"),
        ("robots[0].pose=[0, 0]", "robots[0].pose", "at least 3"),
        ("formation.edges[1].follower=1", "formation.edges[1].follower", "two leaders"),
        ("formation.edges[0].leader=3", "formation.edges", "cycle"),
        ("attacks[0].receiver=4", "attacks[0]", "no link 0 -> 4"),
        ("formation.edges[2].l_d=0", "formation.edges[2].l_d", "greater than 0"),
        ("sim.t_final=nan", "sim.t_final", "finite"),
        ("controller.k1=-inf", "controller.k1", "finite"),
    ],
)
def test_bad_override_names_key_path(override, key_path, fragment):
    assert_problem(load_error("paper-sine", [override]), "paper-sine", key_path, fragment)


@pytest.mark.parametrize(
    ("overrides", "key_path", "fragment"),
    [
        (["leader.v[1].start=nan"], "leader.v[1]", "start and end must be numbers"),
        (["leader.v[1].start=9.0", "leader.v[1].end=6.0"], "leader.v[1]", "must be before end"),
        (["attacks[0].signal.angular_frequency=1.0"], "attacks[0].signal", "exactly one of"),
        (
            ["attacks[0].signal={kind='pulses', times=[1.0], values=[1.0, 2.0]}"],
            "attacks[0].signal",
            "differ in length",
        ),
    ],
)
def test_signal_consistency_errors_name_the_signal_key(overrides, key_path, fragment):
    assert_problem(load_error("paper-sine", overrides), "paper-sine", key_path, fragment)


def test_signal_kind_errors_name_the_signal_key():
    err = load_error("paper-sine", ["attacks[0].signal.kind='square'"])
    assert_problem(err, "paper-sine", "attacks[0].signal", "unknown kind 'square'")


@pytest.mark.parametrize(
    ("override", "key_path"),
    [
        ("robots[1].params.m_b=0", "robots[1].params.m_b"),
        ("robots[1].params.r=-0.1", "robots[1].params.r"),
        ("robots[1].params.m_w=nan", "robots[1].params.m_w"),
        ("robots[1].controller.k1=0", "robots[1].controller.k1"),
    ],
)
def test_bad_per_robot_override_names_key_path(override, key_path):
    err = load_error("paper-sine", [override])
    assert_problem(err, "paper-sine", key_path)


def test_several_errors_are_reported_at_once(tmp_path):
    path = edited(
        tmp_path,
        ("t_final = 80.0", "t_finl = 80.0"),
        ("k1 = 5.0", 'k1 = "fast"'),
        ("m_b = 30.0", "m_b = -30.0"),
        ('pose = [0.0, 0.0, "pi/4"]', "pose = [0.0, 0.0]"),
    )
    err = load_error(path)
    paths = {p.path for p in err.problems}
    assert {"sim.t_finl", "controller.k1", "robot_params.m_b", "robots[0].pose"} <= paths
    lines = err.render().splitlines()
    assert len(lines) == len(err.problems) >= 4
    assert all(line.startswith(f"{path}: ") for line in lines)


def test_several_consistency_errors_are_reported_at_once(tmp_path):
    path = edited(
        tmp_path,
        ("leader = 2\nfollower = 4", "leader = 9\nfollower = 4"),
        ('transmitter = 0\nfield = "v"', 'transmitter = 0\nreceiver = 3\nfield = "v"'),
    )
    err = load_error(path)
    assert_problem(err, path, "formation.edges[3].leader", "unknown robot id 9")
    assert_problem(err, path, "attacks[0]", "no link 0 -> 3")


def test_missing_required_sections(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text('name = "tiny"\n')
    err = load_error(path)
    for key in ("robots", "leader", "formation"):
        assert_problem(err, path, key, "required key is missing")


@pytest.mark.parametrize("content", ["", "\n\n", "# only a comment\n"])
def test_empty_file(content, tmp_path):
    path = tmp_path / "empty.toml"
    path.write_text(content)
    err = load_error(path)
    assert err.render() == f"{path}: is empty"


def test_binary_file(tmp_path):
    path = tmp_path / "data.toml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
    err = load_error(path)
    assert err.render().startswith(f"{path}: ")
    assert "binary" in err.render()


def test_non_utf8_file(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    assert load_error(path).render() == f"{path}: is not UTF-8 text"


@pytest.mark.parametrize(
    "content",
    ["this is not toml\n", "[sim\nt_final = 1\n", "a = 1\na = 2\n", "x = [1, 2\n"],
)
def test_non_toml_text(content, tmp_path):
    path = tmp_path / "notes.toml"
    path.write_text(content)
    err = load_error(path)
    text = err.render()
    assert text.startswith(f"{path}: is not valid TOML")
    assert "(at " in text  # the parser's position is passed on
    assert len(text.splitlines()) == 1


def test_directory_is_not_a_scenario(tmp_path):
    assert "not a regular file" in load_error(tmp_path).render()


def test_unknown_bundled_name_with_hint():
    err = load_error("paper-sin")
    text = err.render()
    assert text.startswith("paper-sin: ")
    assert "unknown scenario" in text
    assert "did you mean 'paper-sine'" in text
    assert "paper-impulse" in text and "paper-sine" in text  # the bundled list


def test_missing_file_says_no_such_file(tmp_path):
    missing = tmp_path / "nope.toml"
    assert load_error(missing).render() == f"{missing}: no such file"
    assert (
        load_error(tmp_path / "gone" / "a.toml")
        .render()
        .endswith(f"no such file, and there is no folder {tmp_path / 'gone'}")
    )
    assert load_error("paper-sine.toml").render() == (
        "paper-sine.toml: no such file; a bundled scenario is named without .toml "
        "(did you mean 'paper-sine'?)"
    )


def test_validate_scenario_uses_the_given_source_name():
    data = tomllib.loads(bundled_text())
    data["sim"]["t_finl"] = 1.0
    with pytest.raises(ScenarioError) as info:
        validate_scenario(data, "my-source")
    assert "my-source: sim.t_finl: unknown key" in info.value.render()


def test_scenario_error_message_is_the_rendered_text():
    err = load_error("paper-sine", ["sim.t_final=0"])
    assert str(err) == err.render()
    assert err.source == "paper-sine"


def test_null_removes_a_key():
    assert parse_override("safety=null") == ("safety", None)
    data = {"safety": {"kind": "barrier"}, "sim": {"t_final": 1.0}}
    assert apply_overrides(data, [("safety", None), ("sim.dt", None)]) == {"sim": {"t_final": 1.0}}
    assert load_scenario("v-through-gap", set=["safety=null"]).safety is None
