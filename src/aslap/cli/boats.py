"""``aslap boats``: simulated ArduPilot Rover boats to rehearse ``aslap fly`` with
(:mod:`aslap.rehearsal.boats`)."""

from __future__ import annotations

import signal
from pathlib import Path

import click

from aslap.cli.base import cli, needs_live, parse_start, signing_options


@cli.command()
@click.option(
    "--model",
    "model_dir",
    type=click.Path(path_type=Path),
    required=True,
    help="A model folder made by aslap fit: the area and the truth the boats read.",
)
@click.option("--team", required=True, help="The team, as for a session: e.g. temp_c:1,ph:1.")
@click.option(
    "--start",
    "starts",
    multiple=True,
    required=True,
    metavar="LAT,LON",
    help="Where each robot starts, in robot order (one for all if given once).",
)
@click.option("--port", type=int, default=14551, show_default=True, help="Robot i sends to PORT+i.")
@click.option(
    "--host", default="127.0.0.1", show_default=True, help="Where the ground station listens."
)
@click.option("--speed", type=float, default=1.5, show_default=True, help="m/s.")
@click.option(
    "--rate",
    type=float,
    default=1.0,
    show_default=True,
    help="NAMED_VALUE_FLOAT readings per second.",
)
@click.option(
    "--loss", type=float, default=0.0, show_default=True, help="Probability of losing each message."
)
@click.option(
    "--outage",
    "outages",
    multiple=True,
    metavar="ROBOT:START:SECONDS",
    help="A robot sends and hears nothing for a while. Repeatable.",
)
@click.option(
    "--mode-switch",
    "mode_switches",
    multiple=True,
    metavar="ROBOT:TIME:MODE",
    help="The crew sets a robot's mode (e.g. 0:20:MANUAL, then 0:40:GUIDED). Repeatable.",
)
@click.option(
    "--gps-noise", type=float, default=0.0, show_default=True, help="Fix noise sd, metres."
)
@click.option(
    "--speedup",
    type=float,
    default=1.0,
    show_default=True,
    help="Simulated seconds per wall second.",
)
@click.option(
    "--truth",
    type=click.Path(path_type=Path),
    default=None,
    help="Another survey CSV of the lake as the truth (default: the model's own survey).",
)
@click.option("--mode", default="GUIDED", show_default=True, help="The boats' first Rover mode.")
@click.option(
    "--disarmed", is_flag=True, help="Start disarmed (the boats do not move until armed)."
)
@click.option(
    "--sysid-base", type=int, default=1, show_default=True, help="Robot i is system SYSID_BASE+i."
)
@click.option(
    "--wp-radius", type=float, default=2.0, show_default=True, help="Arrival radius (WP_RADIUS), m."
)
@click.option(
    "--fence-capacity",
    type=int,
    default=None,
    help="Fence storage, in items: a bigger fence is refused (MAV_MISSION_NO_SPACE).",
)
@click.option(
    "--fence-union",
    is_flag=True,
    help="Inside any inclusion area counts as inside (ArduPilot's FENCE_OPTIONS union "
    "bit); by default a boat must be inside every one, as ArduPilot's default.",
)
@click.option(
    "--gps-loss",
    "gps_losses",
    multiple=True,
    metavar="ROBOT:START:SECONDS",
    help="A robot's GPS has no fix for a while (ArduPilot then sends its last position, "
    "and its EKF failsafe puts it in HOLD after 1 s). Repeatable.",
)
@click.option(
    "--fix-after",
    type=float,
    default=0.0,
    show_default=True,
    help="No GPS fix before this many simulated seconds (GLOBAL_POSITION_INT at 0, 0).",
)
@click.option(
    "--sensor-stop",
    "sensor_stops",
    multiple=True,
    metavar="ROBOT:START:SECONDS",
    help="A robot's sensor sends no reading for a while. Repeatable.",
)
@click.option(
    "--value-component",
    type=int,
    default=None,
    metavar="COMPID",
    help="Readings come from a companion computer with this component id (its own "
    "heartbeat and boot clock), not from the autopilot.",
)
@click.option(
    "--reboot",
    "reboots",
    multiple=True,
    metavar="ROBOT:START:SECONDS",
    help="A robot's autopilot reboots: silent for SECONDS (simulated), then back from a "
    "new UDP port with its boot time from 0 and only its default streams. Repeatable.",
)
@click.option(
    "--crew-goto",
    "crew_gotos",
    multiple=True,
    metavar="ROBOT:TIME:LAT,LON",
    help="The crew's ground station sends a robot somewhere in GUIDED. Repeatable.",
)
@click.option(
    "--param",
    "params",
    multiple=True,
    metavar="NAME=VALUE",
    help="An ArduPilot parameter every boat starts with (e.g. FENCE_RADIUS=30, "
    "SYSID_ENFORCE=1). Repeatable.",
)
@click.option(
    "--param-names",
    type=click.Choice(["4.6", "4.7"]),
    default="4.6",
    show_default=True,
    help="The ArduPilot firmware whose parameter names the boats answer to: 4.7 renamed "
    "SYSID_THISMAV, SYSID_MYGCS and SYSID_ENFORCE to MAV_SYSID, MAV_GCS_SYSID (with "
    "MAV_GCS_SYSID_HI) and MAV_OPTIONS bit 0.",
)
@click.option(
    "--crew-fence-circle",
    "crew_circles",
    multiple=True,
    metavar="LAT,LON,RADIUS",
    help="An inclusion circle (radius in m) already stored as the crew's fence on every "
    "boat; an upload replaces it. Repeatable.",
)
@click.option(
    "--latent-after",
    type=float,
    default=None,
    metavar="SECONDS",
    help="A boat that has stood still this many simulated seconds sends one latent reading "
    "(NAMED_VALUE_FLOAT named after the latent): the truth there plus the survey's latent "
    "noise, as a settled probe would.",
)
@signing_options
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--duration", type=float, default=None, help="Stop after this many simulated seconds."
)
@click.option(
    "--record",
    type=click.Path(path_type=Path),
    default=None,
    help="Append a JSON line per message received and per event.",
)
def boats(
    model_dir: Path,
    team: str,
    starts: tuple[str, ...],
    outages: tuple[str, ...],
    mode_switches: tuple[str, ...],
    gps_losses: tuple[str, ...],
    sensor_stops: tuple[str, ...],
    crew_gotos: tuple[str, ...],
    reboots: tuple[str, ...],
    truth: Path | None,
    disarmed: bool,
    record: Path | None,
    params: tuple[str, ...],
    crew_circles: tuple[str, ...],
    signing_key: Path | None,
    signing_passphrase_file: Path | None,
    **kw,
) -> None:
    """Simulated ArduPilot Rover boats, one per robot of TEAM, each sending to
    udpout:HOST:PORT+i as system SYSID_BASE+i, reading the model's truth; until Ctrl-C,
    SIGTERM or --duration."""
    needs_live("boats")
    from aslap.field.model import Model
    from aslap.live.signing import key_of
    from aslap.rehearsal import boats as fleet_boats
    from aslap.rehearsal.params import parse_param

    key = key_of(signing_key, signing_passphrase_file)
    config = fleet_boats.BoatsConfig(
        outages=tuple(fleet_boats.parse_outage(t) for t in outages),
        mode_switches=tuple(fleet_boats.parse_mode_switch(t) for t in mode_switches),
        gps_losses=tuple(fleet_boats.parse_gps_loss(t) for t in gps_losses),
        sensor_stops=tuple(fleet_boats.parse_sensor_stop(t) for t in sensor_stops),
        crew_gotos=tuple(fleet_boats.parse_crew_goto(t) for t in crew_gotos),
        reboots=tuple(fleet_boats.parse_reboot(t) for t in reboots),
        armed=not disarmed,
        params=tuple(parse_param(t) for t in params),
        crew_fence=tuple(fleet_boats.parse_circle(t) for t in crew_circles),
        signing_key=key,
        **kw,
    )
    places = [parse_start(t) for t in starts]
    model = Model.load(model_dir)
    Z = phi = None
    if truth is not None:
        from aslap.data.survey import load_survey
        from aslap.field.replay import truth_from_survey

        w = model.world
        Z, phi = truth_from_survey(model, load_survey(truth, w.observables, w.latent))
    recorder = fleet_boats.Recorder(record) if record is not None else None

    def log(entry: dict) -> None:
        if recorder is not None:
            recorder(entry)
        line = fleet_boats.describe(entry)
        if line is not None:
            click.echo(line)

    stopped = []
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        fleet = fleet_boats.open_fleet(
            model, team, places, config, truth=Z, latent_truth=phi, log=log
        )
        for boat in fleet.boats:
            s = boat.spec
            click.echo(
                f"boats: robot {s.robot} ({boat.probe.name}) sysid {s.sysid} → "
                f"udpout:{config.host}:{config.port + s.robot} "
                f"from {s.start[0]:.7f},{s.start[1]:.7f}, {config.mode}, "
                f"{'armed' if s.armed else 'disarmed'}, ×{config.speedup:g}"
            )
        for s in handlers:
            signal.signal(s, lambda *_: stopped.append(True))
        try:
            fleet.run(config.duration, stop=lambda: bool(stopped))
        finally:
            fleet.close()
        click.echo(f"boats: stopped at {fleet.sim_time():.1f} s (simulated)")
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
        if recorder is not None:
            recorder.close()
