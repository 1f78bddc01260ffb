"""Root of the ``dreamerad`` command: maps each subcommand group to the module implementing it and imports that
module only when the group is used (so ``dreamerad scenes ...`` never imports torch)."""

from __future__ import annotations

import importlib
import sys
from dataclasses import dataclass

import click

from dreamerad_data.extras import OPTIONAL_PACKAGES, MissingPackageError, missing_package_message, require


@dataclass(frozen=True)
class GroupRef:
    """Where a subcommand lives: ``module:attribute`` of a click command, its one-line help, and the optional
    packages it cannot run without (checked before its module is imported)."""

    module: str
    attribute: str
    help: str
    needs: tuple[str, ...] = ()


#: Subcommand name -> implementing module. Only the chosen one is imported.
GROUPS: dict[str, GroupRef] = {
    "scenes": GroupRef("dreamerad_data.commands.scenes", "scenes", "Synthesize, inspect and show scene shards."),
    "golden": GroupRef("eval.pdm.golden_check", "golden_command", "Check eval.pdm against NavSim golden vectors."),
    "vocab": GroupRef("dreamerad_data.commands.vocab", "vocab", "Build and inspect trajectory vocabularies."),
    "labels": GroupRef("dreamerad_data.commands.labels", "labels", "Score filtered vocabularies into reward-label shards."),
    "agents": GroupRef("dreamerad_data.commands.agents", "agents", "Run baseline agents into submissions."),
    "evaluate": GroupRef("eval.leaderboard.commands", "evaluate", "EPDMS leaderboard evaluation of a submission."),
    "latents": GroupRef(
        "dreamerad_models.commands", "latents", "Encode scene frames into latent shards with a trained autoencoder (torch).",
        needs=("torch",),
    ),
    "imagine": GroupRef(
        "dreamerad_models.imagine", "imagine_command", "Decode a world-model rollout beside the ground truth (torch, extra viz).",
        needs=("torch",),
    ),
    "train": GroupRef(
        "dreamerad_models.commands", "train", "Train the autoencoder, world model, reward model, SFT policy and GRPO (torch).",
        needs=("torch",),
    ),
    "import": GroupRef(
        "dreamerad_data.commands.importers", "import_group", "Import NavSim logs + nuPlan maps, NavSim metric caches or MCAP files as scene shards."
    ),
    "render": GroupRef("dreamerad_data.commands.render", "render", "Draw a scene as a bird's-eye view PNG or GIF (extra viz)."),
    "export": GroupRef("dreamerad_data.commands.export", "export", "Export scenes to MCAP (extra viz), or labels as GTRS score pickles."),
}

#: Errors that are the user's input or environment, shown as one line (no traceback) with exit status 2.
_USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, MissingPackageError)


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(GROUPS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        ref = GROUPS.get(cmd_name)
        if ref is None:
            return None
        for package in ref.needs:
            require(package, f"dreamerad {cmd_name}")
        command = getattr(importlib.import_module(ref.module), ref.attribute)
        return command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, GROUPS[name].help) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


def _print_version(ctx: click.Context, _param: click.Parameter, value: bool) -> None:
    """``--version``: print ``dreamerad VERSION`` (the installed toolkit's) and exit 0."""
    if not value or ctx.resilient_parsing:
        return
    from eval.pdm.versions import toolkit_version

    click.echo(f"dreamerad {toolkit_version()}")
    ctx.exit(0)


def _missing_optional_package(exc: ImportError, args: list[str]) -> str | None:
    """The one-line error when ``exc`` (or the error it was raised from) is a missing optional package, else None."""
    error: BaseException | None = exc
    while error is not None:
        package = (getattr(error, "name", None) or "").split(".")[0]
        if isinstance(error, ModuleNotFoundError) and package in OPTIONAL_PACKAGES:
            command = next((a for a in args if not a.startswith("-")), "")
            return missing_package_message(package, f"dreamerad {command}".rstrip())
        error = error.__cause__ or error.__context__
    return None


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--version", is_flag=True, expose_value=False, is_eager=True, callback=_print_version,
              help="Print the toolkit version and exit.")
@click.option("--traceback", is_flag=True, help="Show the full traceback of an input error.")
@click.pass_context
def root(ctx: click.Context, traceback: bool) -> None:
    """DreamerAD toolkit: NavSim-faithful scoring, reward-label datasets and latent world-model RL."""
    ctx.obj = {"traceback": traceback}


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: run the command; input errors become one line on stderr and exit 2."""
    args = sys.argv[1:] if argv is None else argv
    try:
        status = root.main(args=args, prog_name="dreamerad", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except _USER_ERRORS as exc:
        if "--traceback" in args:
            raise
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except ImportError as exc:
        message = _missing_optional_package(exc, args)
        if message is None or "--traceback" in args:
            raise
        click.echo(f"error: {message}", err=True)
        sys.exit(2)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    if isinstance(status, int) and status != 0:  # click returns a command's ctx.exit(code) in this mode
        sys.exit(status)
