"""`python -m phalanx.fleet robot ID --connect ADDR ...` and `... attacker --connect ADDR`:
the processes a fleet run starts (`phalanx fleet-robot` is the same robot, started by hand)."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    from ._lifeline import die_with_parent

    die_with_parent()  # first: the earlier, the narrower the window an orphan can slip through
    parser = argparse.ArgumentParser(prog="python -m phalanx.fleet")
    roles = parser.add_subparsers(dest="role", required=True)
    robot = roles.add_parser("robot")
    robot.add_argument("id", type=int)
    robot.add_argument("--connect", required=True)
    robot.add_argument("--host", default="127.0.0.1")
    robot.add_argument("--keys")
    robot.add_argument("--insecure", action="store_true")
    attacker = roles.add_parser("attacker")
    attacker.add_argument("--connect", required=True)
    attacker.add_argument("--host", default="127.0.0.1")
    args = parser.parse_args(argv)
    if args.role == "robot":
        from ._robot_process import run_robot

        return run_robot(args.id, args.connect, None if args.insecure else args.keys, args.host)
    from ._attacker import run_attacker

    return run_attacker(args.connect, args.host)


if __name__ == "__main__":
    sys.exit(main())
