"""The click layer: parse options, call one library function per command, map errors to exits.

Each command lives in its own module under ``amtlog.cli`` and is imported only when it runs,
so ``amtlog --help`` stays fast (numpy and polars are not imported for it).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import warnings
from typing import Any

import click

from amtlog import __version__

# command name -> (module, attribute, one-line help shown by `amtlog --help`)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "info": ("amtlog.cli.info_cmd", "info", "Describe recordings: channels, rates, start-ups."),
    "simulate": ("amtlog.cli.simulate_cmd", "simulate", "Simulate recordings with known truth."),
    "estimate": ("amtlog.cli.estimate_cmd", "estimate", "Load torque and inertia per start-up."),
    "fit-clutch": ("amtlog.cli.clutch_cmd", "fit_clutch", "Clutch curve, kiss point and wear."),
    "report": ("amtlog.cli.report_cmd", "report", "Tables, plots and soft-start checks for CI."),
}


def metavar_for(param: click.Parameter) -> str | None:
    """The one metavar style: FILE, DIR, PATH (either), N (a whole number), NUMBER; a
    choice shows its choices.  None leaves click's own (flags, choices, explicit ones)."""
    t = param.type
    if isinstance(t, click.Path):
        return "FILE" if not t.dir_okay else "DIR" if not t.file_okay else "PATH"
    if isinstance(t, click.types.IntParamType):
        return "N"
    if isinstance(t, click.types.FloatParamType):
        return "NUMBER"
    return None


def with_conventions(cmd: click.Command) -> click.Command:
    """Give every option of ``cmd`` the one metavar style (see :func:`metavar_for`)."""
    for p in cmd.params:
        if isinstance(p, click.Option) and not p.is_flag and p.metavar is None:
            p.metavar = metavar_for(p)
    return cmd


class LazyGroup(click.Group):
    """The command group: each command's module is imported only when it runs (fast ``--help``)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [n for n in COMMANDS if self._available(n)]

    @staticmethod
    def _available(name: str) -> bool:
        return importlib.util.find_spec(COMMANDS[name][0]) is not None

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS or not self._available(cmd_name):
            return None
        module, attr, _ = COMMANDS[cmd_name]
        cmd = getattr(importlib.import_module(module), attr)
        assert isinstance(cmd, click.Command)
        return with_conventions(cmd)

    def resolve_command(
        self, ctx: click.Context, args: list[str]
    ) -> tuple[str | None, click.Command | None, list[str]]:
        name = args[0] if args else ""
        if name and not name.startswith("-") and self.get_command(ctx, name) is None:
            import difflib

            close = difflib.get_close_matches(name, self.list_commands(ctx), n=1, cutoff=0.6)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            ctx.fail(
                f"no such command {name!r}.{hint} Commands: {', '.join(self.list_commands(ctx))}."
            )
        return super().resolve_command(ctx, args)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(n, COMMANDS[n][2]) for n in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


def _print_version(ctx: click.Context, _param: click.Parameter, value: bool) -> None:
    if not value or ctx.resilient_parsing:
        return
    from amtlog.estimate.kernels import BACKEND as fit  # the kernel chosen at import
    from amtlog.estimate.kernels import C_STALE

    click.echo(f"amtlog {__version__} (joint fit in {fit}{'; ' + C_STALE if C_STALE else ''})")
    ctx.exit()


@click.group(
    cls=LazyGroup,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
    epilog="""\b
Examples:
  amtlog simulate run.mcap --startups 4 --truth run.truth.json
  amtlog info run.mcap
  amtlog estimate run.mcap --bed bed.toml --out results/
  amtlog fit-clutch --kiss-test kiss.mcap --bed bed.toml --out clutch.toml
  amtlog fit-clutch week1.mcap week2.mcap --bed bed.toml --out clutch.toml
  amtlog report results/ --format markdown

Exit codes are listed in docs/exit-codes.md.  Shell completion (bash, zsh, fish):
  eval "$(_AMTLOG_COMPLETE=bash_source amtlog)"   # in ~/.bashrc; zsh_source, fish_source""",
)
@click.option(
    "-V",
    "--version",
    is_flag=True,
    expose_value=False,
    is_eager=True,
    callback=_print_version,
    help="Show the version, and whether the joint fit runs in C or numpy, and exit.",
)
@click.option("--debug", is_flag=True, help="Show the traceback of an error.")
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """amtlog: load parameters and clutch state from AMT soft-starter recordings.

    Reads start-up recordings (MCAP or CSV), finds every start-up, estimates the load's
    resistance torque and equivalent inertia, fits the clutch curve and its wear, and writes
    reports that people read and CI gates on.
    """
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug


ABORTED = 130  # 128 + SIGINT, as a shell reports a command stopped by Ctrl-C


def _aborted() -> None:
    """Ctrl-C: one line, exit 130, no traceback.  The ``finally`` blocks on the way here have
    removed temporary files and ended worker processes (:mod:`amtlog.workers`); a second
    Ctrl-C is ignored from the first on (:func:`_on_sigint`), so it cannot cut them short."""
    import contextlib

    with contextlib.suppress(OSError, ValueError):
        sys.stdout.flush()
    print("amtlog: aborted", file=sys.stderr, flush=True)
    sys.exit(ABORTED)


def _on_sigint(_signum: int, _frame: object) -> None:
    import signal

    # the first Ctrl-C stops the work; a second one must not cut its clean-up short
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


def _unraisable(u: Any) -> None:
    """A Ctrl-C that came while a finalizer ran (a file or generator closed by the collector)
    is swallowed there, with an "Exception ignored" traceback: none is printed, and it is
    raised again in the main flow, where it stops the work."""
    if isinstance(u.exc_value, KeyboardInterrupt) or u.exc_type is KeyboardInterrupt:
        import os
        import signal

        signal.signal(signal.SIGINT, _on_sigint)
        os.kill(os.getpid(), signal.SIGINT)
        return
    sys.__unraisablehook__(u)


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the CLI and map every amtlog error to its exit code and one line."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, _on_sigint)
        previous_hook = sys.unraisablehook
        sys.unraisablehook = _unraisable
    try:
        _main(argv)
    finally:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, previous)
            sys.unraisablehook = previous_hook


def _main(argv: list[str] | None) -> None:
    from amtlog.errors import AmtlogError, ExitCode

    args = sys.argv[1:] if argv is None else argv
    debug = "--debug" in args
    try:
        with warnings.catch_warnings():  # restored after: main() may run in a test process
            from amtlog.pywarnings import install

            install()
            rv: Any = cli.main(args=args, prog_name="amtlog", standalone_mode=False)
    except AmtlogError as exc:
        if debug:
            raise
        for line in exc.lines():
            click.echo(line, err=True)
        sys.exit(int(exc.exit_code))
    except click.exceptions.Abort:
        _aborted()
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        _aborted()
    except BrokenPipeError:
        sys.exit(0)
    except Exception as exc:
        if debug:
            raise
        from amtlog.errors import one_line

        click.echo(
            "amtlog: internal error: "
            + one_line(f"{type(exc).__name__}: {exc} (run with --debug for details)"),
            err=True,
        )
        sys.exit(int(ExitCode.INTERNAL))
    sys.exit(int(rv) if isinstance(rv, int) else 0)
