"""The ``aslap`` command line: parse options, build configuration, call the library,
report. No modelling logic lives here.

- :mod:`.base`: the ``aslap`` group, the shared world and scenario options, configs;
- :mod:`.missions`: ``simulate`` and ``experiment`` (one setting or a sweep);
- :mod:`.field`: ``fit`` and ``session new|step|status|replay``;
- :mod:`.boats`: ``boats``, simulated ArduPilot boats to rehearse ``fly`` with;
- here: ``report``, ``data fetch`` and the entry point, where every failure becomes one
  ``error:`` line and an exit status."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from aslap.cli import boats, field, fly, missions  # noqa: F401  (they register their commands)
from aslap.cli.base import Interrupted, cli
from aslap.errors import InputError, NumericalError


@cli.command()
@click.argument("folder", type=click.Path(path_type=Path))
@click.option(
    "--maps",
    type=click.Choice(["auto", "require", "none"]),
    default="auto",
    show_default=True,
    help="Each setting's map where the run has one (auto), an error unless every setting "
    "has one (require), or no maps: a smaller file (none).",
)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=None,
    help="Where to write the report (default FOLDER/report.html).",
)
def report(folder: Path, maps: str, out: Path | None) -> None:
    """One self-contained HTML report (no request leaves the file) of an experiment, a
    sweep or a field session in FOLDER: error curves with bands and the oracle floor,
    calibration, distinct cells, each setting's map with a step slider, the configuration
    and the world; or a session's live map, tracks, readings and next waypoints."""
    import time

    from aslap.report import write_report

    t0 = time.perf_counter()
    path = write_report(folder, out, maps)
    size = path.stat().st_size / 1e6
    click.echo(f"wrote {path} ({size:.1f} MB, {time.perf_counter() - t0:.1f} s)")


@cli.group()
def data() -> None:
    """Public datasets (downloaded into a user cache, never shipped)."""


@data.command("fetch")
@click.argument("name")
@click.option("--url", default=None, help="A mirror serving the same file (hash still checked).")
@click.option("--force", is_flag=True, help="Download again even if cached.")
def data_fetch(name: str, url: str | None, force: bool) -> None:
    """Download dataset NAME (lac-hertel) into the cache and verify its SHA-256."""
    from aslap.data.fetch import fetch

    path = fetch(name, url=url, force=force)
    click.echo(f"{name}: {path}")


def main(argv: list[str] | None = None) -> int:
    """Entry point: every failure becomes one ``error:`` line and an exit status."""
    try:
        rv = cli.main(args=argv, prog_name="aslap", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except Interrupted as exc:
        click.echo(str(exc), err=True)
        return 130
    except click.exceptions.Abort:
        click.echo("error: aborted", err=True)
        return 130
    except click.ClickException as exc:
        msg = " ".join(exc.format_message().split())
        click.echo(f"error: {msg}", err=True)
        return 2
    except InputError as exc:
        click.echo(f"error: {exc}", err=True)
        return 2
    except NumericalError as exc:
        click.echo(f"error: numerical failure: {exc}", err=True)
        return 1
    except KeyboardInterrupt:
        click.echo("error: interrupted", err=True)
        return 130
    except OSError as exc:  # the system's fault (a full disk, a lost mount), not the input's
        where = f": {exc.filename}" if exc.filename else ""
        click.echo(f"error: {exc.strerror or exc}{where}", err=True)
        return 1
    return rv if isinstance(rv, int) else 0


def console_main() -> None:
    sys.exit(main())
