"""`phalanx keys`, `phalanx fleet` and `phalanx fleet-robot`: robots as processes on a real
network with authenticated messages (fleet/, docs/fleet.md). Registered on the app by
cli/_commands.py."""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Annotated

import typer

from ._common import console, fail, on_interrupt, reports_errors, writable_dir

SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a scenario key, e.g. --set sim.control_rate=100."),
]


DEFAULT_RATE = 100.0  # [Hz] a fleet's control rate where the scenario has none


def register(app: typer.Typer) -> None:
    app.command("keys")(reports_errors(keys))
    app.command("fleet")(reports_errors(fleet))
    app.command("fleet-robot")(reports_errors(fleet_robot))


def keys(
    folder: Annotated[Path, typer.Argument(help="The folder to write (created, mode 0700).")],
    scenario: Annotated[
        str, typer.Option("--scenario", "-s", help="The scenario whose links get keys.")
    ],
    per: Annotated[
        str, typer.Option("--per", help="link: one secret per link; sender: one per leader.")
    ] = "link",
) -> None:
    """Write one 256-bit secret per link of a scenario's formation (or per sender), each in a
    file of its own readable by you only (mode 0600), with a manifest that lists the links
    and each key's fingerprint, never the secret."""
    import phalanx as px

    from ..fleet._keys import links_of, write_keys

    if per not in ("link", "sender"):
        raise fail(f"--per {per!r}: choose link or sender")
    scn = px.load_scenario(scenario)
    written = write_keys(folder, links_of(scn), per=per, scenario_name=scn.name)  # type: ignore[arg-type]
    console.print(f"wrote {len(written) - 1} key(s) and the manifest to {folder}", highlight=False)


def fleet(
    scenario: Annotated[str, typer.Argument(help="A scenario file (TOML) or a bundled name.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")] = Path("runs/fleet"),
    keys: Annotated[
        Path | None, typer.Option("--keys", help="The folder `phalanx keys` wrote.")
    ] = None,
    insecure: Annotated[
        bool, typer.Option("--insecure", help="No keys: messages are not authenticated.")
    ] = False,
    mode: Annotated[
        str,
        typer.Option("--mode", help="lockstep (the simulated clock) or realtime (the wall clock)."),
    ] = "lockstep",
    attacker: Annotated[
        str | None,
        typer.Option("--attacker", help="forge, replay, delay, drop, flood or scenario."),
    ] = None,
    stolen_key: Annotated[
        bool, typer.Option("--stolen-key", help="The attacker has the links' keys.")
    ] = False,
    delay: Annotated[float, typer.Option(help="[s] the delay attacker's hold.")] = 0.1,
    lag: Annotated[
        float | None, typer.Option(help="[s] the replay attacker's age of resent frames.")
    ] = None,
    set_: SetOption = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Run a scenario with one OS process per robot (and one per attacker) on a real network
    (ZeroMQ over TCP, on [fleet] host: 127.0.0.1 by default). Writes result.nc (the layout of
    `phalanx run`, plus each link's message counters), scenario.toml and each process's log."""
    import phalanx as px

    from ..fleet._attacker import KINDS
    from ..io._atomic import write_text
    from ..io._interrupt import received

    if mode not in ("lockstep", "realtime"):
        raise fail(f"--mode {mode!r}: choose lockstep or realtime")
    if attacker is not None and attacker not in KINDS:
        raise fail(f"--attacker {attacker!r}: choose one of {', '.join(KINDS)}")
    if keys is None and not insecure:
        raise fail("give --keys FOLDER (written by `phalanx keys`), or --insecure to run "
                   "without authentication")  # fmt: skip
    if keys is not None and insecure:
        raise fail("--keys and --insecure: choose one")
    if stolen_key and (attacker is None or keys is None):
        raise fail("--stolen-key needs --attacker and --keys")
    if keys is not None and not keys.is_dir():
        raise fail(f"--keys {keys}: no such folder (write it with `phalanx keys {keys} "
                   f"--scenario {scenario}`)")  # fmt: skip
    scn = px.load_scenario(scenario, set=set_ or [])
    if scn.sim.control_rate is None:  # a fleet is digital: its computers need a rate
        scn = px.load_scenario(scenario, set=[*(set_ or []), f"sim.control_rate={DEFAULT_RATE:g}"])
        console.print(f"sim.control_rate is not set: the robots' computers run at "
                      f"{DEFAULT_RATE:g} Hz (--set sim.control_rate=RATE to choose)")  # fmt: skip
    out = writable_dir(out)
    if insecure:
        console.print("[bold red]INSECURE[/]: the links' messages are not authenticated "
                      "(--insecure)")  # fmt: skip
    px.enable_compilation_cache()
    on_interrupt(f"no result.nc was written in {out}")
    failure = None
    try:
        ds = px.run_fleet(scn, keys=keys, insecure=insecure, mode=mode, attacker=attacker,
                          stolen_key=stolen_key, delay=delay, lag=lag, logs=out / "logs",
                          progress=not quiet)  # fmt: skip
    except px.SimulationError as exc:
        ds, failure = exc.dataset, exc
    except px.RunInterrupted as exc:
        if exc.dataset is None:
            raise
        px.save(exc.dataset, out / "result.nc")
        write_text(out / "scenario.toml", scn.to_toml())
        from ..io._interrupt import Interrupted

        raise Interrupted(
            received() or signal.SIGINT,
            f"the samples up to t = {float(exc.dataset.time[-1]):g} s are in {out / 'result.nc'}",
        ) from None
    px.save(ds, out / "result.nc")
    write_text(out / "scenario.toml", scn.to_toml())
    _summary(ds)
    console.print(f"wrote {out / 'result.nc'} ({ds.attrs['fleet_security']})", highlight=False)
    if failure is not None:
        raise fail(str(failure).splitlines()[0], failure.exit_code)


def _summary(ds) -> None:
    """Per follower: the formation error and what its link carried."""
    from rich.table import Table

    table = Table(title=f"fleet run ({ds.attrs['fleet_mode']}, attacker: "
                  f"{ds.attrs['fleet_attacker']})")  # fmt: skip
    for col in ("robot", "rms |e1| [m]", "accepted", "forged", "replayed", "stale", "malformed",
                "max age [s]"):  # fmt: skip
        table.add_column(col, justify="right")
    last = ds.isel(time=-1)
    for rid in ds.robot.values:
        if int(ds.leader.sel(robot=rid)) < 0:
            continue
        e1 = ds.e1.sel(robot=rid)
        rej = last.messages_rejected.sel(robot=rid)
        table.add_row(
            str(int(rid)),
            f"{float((e1**2).mean()) ** 0.5:.4f}",
            f"{int(last.messages_accepted.sel(robot=rid))}",
            *(f"{int(rej.sel(reason=r))}" for r in ("forged", "replayed", "stale", "malformed")),
            f"{float(ds.packet_age.sel(robot=rid).max()):.3f}",
        )
    console.print(table)


def fleet_robot(
    robot: Annotated[int, typer.Argument(help="The robot's id in the scenario.")],
    connect: Annotated[
        str, typer.Option("--connect", help="The orchestrator's address, tcp://HOST:PORT.")
    ],
    keys: Annotated[Path | None, typer.Option("--keys", help="The keys folder.")] = None,
    insecure: Annotated[bool, typer.Option("--insecure", help="Run without keys.")] = False,
    host: Annotated[str, typer.Option("--host", help="The address to listen on.")] = "127.0.0.1",
) -> None:
    """Start one robot of a fleet by hand (a robot named in [fleet] external): it connects to
    the orchestrator, takes the scenario from it, and refuses to start without its keys."""
    from ..fleet._robot_process import run_robot

    if keys is None and not insecure:
        raise fail("give --keys FOLDER, or --insecure")
    code = run_robot(robot, connect, None if keys is None else str(keys), host)
    if code:
        raise typer.Exit(code)
