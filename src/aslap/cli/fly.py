"""``aslap fly``: command a session's boats over MAVLink (:mod:`aslap.live.fly`)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from aslap.cli.base import cli, needs_live, signing_options
from aslap.config import PLAN_FOR
from aslap.errors import InputError


def _robots(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        out = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise InputError(f"--robots {text!r}: expected robot numbers such as 0,2") from None
    if not out or len(set(out)) != len(out):
        raise InputError(f"--robots {text!r}: expected distinct robot numbers such as 0,2")
    return out


def _same_goal(session, goal: str | None, plan_for: str | None) -> None:
    """``--goal`` and ``--plan-for`` on fly are checks, not settings: a flight plans for
    the goal the session was made with, as it flies its planner and budgets; given, they
    must be the session's (the crew flies the session it means), else an InputError."""
    from aslap.planning.goals import Goal

    have = session.goal.text
    if goal is not None and Goal.parse(goal).text != have:
        raise InputError(
            f"--goal {goal}: this session plans for {have} (set by aslap session new "
            "--goal; a flight keeps a session's goal, planner and budgets); start a new "
            "session for another goal, or leave --goal out"
        )
    if plan_for is not None and plan_for != session.config.plan_for:
        raise InputError(
            f"--plan-for {plan_for}: this session plans for "
            f"{'its goal' if session.config.plan_for == 'goal' else 'the map'} (set by aslap "
            "session new --plan-for); start a new session to change it, or leave it out"
        )


@cli.command()
@click.argument("folder", type=click.Path(path_type=Path))
@click.option(
    "--vehicle",
    "vehicles",
    multiple=True,
    metavar="ROBOT=CONNECTION[@SYSID]",
    help="A boat: the session's robot, a pymavlink connection (udpin:0.0.0.0:14551, "
    "udpout:, tcp:, tcpin:, /dev/ttyUSB0,57600) and the boat's system id where several "
    "share the link (else the first boat heard on it). Repeatable.",
)
@click.option(
    "--fleet",
    type=click.Path(path_type=Path),
    default=None,
    help="The boats as a TOML file of [[vehicle]] tables (robot, connection, sysid, "
    "value_name, readings_log).",
)
@click.option("--robots", default=None, help="Fly only these robots (e.g. 0,2).")
@click.option(
    "--value-name",
    "value_names",
    multiple=True,
    metavar="ROBOT=NAME",
    help="The NAMED_VALUE_FLOAT name of a robot's readings (default: its sensor's name cut "
    "to 10 characters).",
)
@click.option(
    "--readings-log",
    "readings_logs",
    multiple=True,
    metavar="ROBOT=PATH",
    help="Follow a CSV (time,value) that the robot's sonde logger appends to, instead of "
    "NAMED_VALUE_FLOAT.",
)
@click.option(
    "--value-component",
    "value_components",
    multiple=True,
    metavar="ROBOT=COMPID",
    help="Take a robot's readings from this MAVLink component (a companion computer, on "
    "its own clock) instead of the autopilot's.",
)
@signing_options
@click.option(
    "--command",
    type=click.Choice(["guided", "mission"]),
    default="guided",
    show_default=True,
    help="GUIDED position targets, or one-item missions flown in AUTO.",
)
@click.option(
    "--resend",
    type=float,
    default=3.0,
    show_default=True,
    help="Seconds between re-sends of a target.",
)
@click.option(
    "--radius", type=float, default=None, help="Acceptance radius, metres (default half a cell)."
)
@click.option(
    "--source-system",
    type=int,
    default=250,
    show_default=True,
    help="aslap's MAVLink system id (never 255, the GCS's).",
)
@click.option(
    "--link-timeout",
    type=float,
    default=5.0,
    show_default=True,
    help="Seconds without a heartbeat before a boat is lost.",
)
@click.option(
    "--connect-timeout",
    type=float,
    default=15.0,
    show_default=True,
    help="Seconds to wait for each boat at the start.",
)
@click.option(
    "--maps-every",
    type=float,
    default=30.0,
    show_default=True,
    help="Seconds between refreshes of the maps.",
)
@click.option(
    "--fence-policy",
    type=click.Choice(["check", "keep", "replace"]),
    default="check",
    show_default=True,
    help="check: upload and enable the area as each boat's fence only where no breach could "
    "switch its mode (FENCE_TYPE, FENCE_RADIUS, FENCE_ACTION, home), else stop; keep: touch "
    "no fence; replace: upload and enable it all the same (the crew's consent). The crew's "
    "fence is backed up and put back at every exit.",
)
@click.option("--no-fence", is_flag=True, help="The same as --fence-policy keep.")
@click.option(
    "--check",
    is_flag=True,
    help="Connect and read, change nothing, and say per boat whether a flight would work "
    "(exit 0) or why not (exit 2).",
)
@click.option(
    "--restore-fence",
    is_flag=True,
    help="Only put back the fences a flight killed before its exit left changed, then stop.",
)
@click.option(
    "--dry-run",
    is_flag=True,
    help="Connect, read, plan and write, but send no command and no fence.",
)
@click.option(
    "--take-control", is_flag=True, help="Switch armed boats to GUIDED at the start (only then)."
)
@click.option(
    "--steps", type=int, default=None, help="Stop once every boat made this many decisions."
)
@click.option("--until-sd", type=float, default=None, help="Stop once φ̂'s mean sd is below this.")
@click.option(
    "--timezone",
    default=None,
    help="The zone of --readings-log and --latent-log times written without one.",
)
@click.option(
    "--latent-log",
    "latent_logs",
    multiple=True,
    type=click.Path(path_type=Path),
    metavar="FILE",
    help="Follow a CSV of latent readings the crew appends to (the columns of session step "
    "--latent-readings files: robot,time,lat,lon,value). Repeatable.",
)
@click.option(
    "--latent-samples",
    type=int,
    default=0,
    show_default=True,
    help="Latent samples the crew will take: at a decision, a boat in the cell where the "
    "next one pays most is held there for one (the session must model g's error).",
)
@click.option(
    "--latent-dwell",
    type=float,
    default=120.0,
    show_default=True,
    help="Seconds a boat is held for a latent sample at most.",
)
@click.option(
    "--goal",
    default=None,
    metavar="map|below:VALUE|above:VALUE|max|min",
    help="A check, not a setting: the flight plans for the goal the session was made with "
    "(aslap session new --goal), as it keeps its planner and budgets; given, it must be "
    "the session's, else fly stops before anything is sent or written.",
)
@click.option(
    "--plan-for",
    type=click.Choice(PLAN_FOR),
    default=None,
    help="A check like --goal: it must be the session's (aslap session new --plan-for).",
)
def fly(
    folder: Path,
    vehicles,
    fleet,
    robots,
    value_names,
    readings_logs,
    value_components,
    signing_key,
    signing_passphrase_file,
    goal,
    plan_for,
    **kw,
) -> None:
    """Fly the session in FOLDER: read each boat's readings and position over MAVLink,
    decide on arrival, send the next waypoint, commit every step. The crew stays in
    charge: only armed boats in GUIDED are commanded. Ctrl-C stops commanding and
    commits. The boats are planned for the session's goal (aslap session new --goal)."""
    needs_live("fly")
    from aslap.data.times import validate_timezone
    from aslap.field.folder import session_of
    from aslap.live.fleet import build_fleet, parse_pairs, parse_vehicle, read_fleet
    from aslap.live.fly import Flight
    from aslap.live.settings import FlyConfig
    from aslap.live.signing import key_of
    from aslap.live.view import Table

    if kw["timezone"] is not None:
        kw["timezone"] = validate_timezone(kw["timezone"])
    kw["latent_logs"] = tuple(dict.fromkeys(kw["latent_logs"]))
    key = key_of(signing_key, signing_passphrase_file)
    # the options are its fields
    if kw.pop("no_fence"):
        kw["fence_policy"] = "keep"
    config = FlyConfig(signing_key=key, **kw)
    entries = []
    for text in vehicles:
        robot, conn, sysid = parse_vehicle(text)
        entries.append({"robot": robot, "connection": conn, "sysid": sysid})
    if fleet is not None:
        entries += read_fleet(fleet)
    if not entries:
        raise InputError("no boats: give --vehicle ROBOT=CONNECTION (repeatable) or --fleet")
    session = session_of(Path(folder))
    _same_goal(session, goal, plan_for)
    sensors = [session.robot_sensor(r) for r in range(session.team.n_robots)]
    boats = build_fleet(
        entries,
        sensors,
        _robots(robots),
        parse_pairs(value_names, "--value-name"),
        parse_pairs(readings_logs, "--readings-log"),
        parse_pairs(value_components, "--value-component"),
        session.model.world.latent,
    )
    table = Table() if sys.stdout.isatty() else None
    say = table.say if table is not None else (lambda line: click.echo(line))
    flight = Flight(folder, boats, config, say=say, view=table)
    summary = flight.run()
    if table is not None:
        for line in table.events:
            click.echo(line)
    if config.check or config.restore_fence:
        return
    kept = ", ".join(f"robot {r}: {n}" for r, n in summary["readings"].items())
    click.echo(
        f"fly: step {summary['step']}, {summary['log_rows']} readings in the session; "
        f"taken in this run: {kept}"
    )
    if summary["latent"]:
        click.echo(
            f"fly: {summary['latent']} latent reading(s) told in this run, "
            f"{summary['latent_rows']} in the session"
        )
    words = {
        "nan": "not a number",
        "range": "out of range",
        "old": "older than the track",
        "nofix": "without a GPS fix",
    }
    dropped = [
        f"robot {r}: " + ", ".join(f"{n} {words[k]}" for k, n in d.items() if n)
        for r, d in summary["dropped"].items()
        if any(d.values())
    ]
    if dropped:
        click.echo(f"fly: dropped {'; '.join(dropped)}")
    if not flight.session.goal.is_map:
        from aslap.field.goal import goal_line

        click.echo(f"fly: {goal_line(flight.session.goal_now().status())}")
