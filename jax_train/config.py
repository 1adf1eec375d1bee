"""Option settings from a config file: a recipe is a file, not a command to copy.

A config is a TOML file (``jax_train/configs/``) of sections, one per stage
of a recipe, whose keys are the long option names of the script that runs
the stage (``train.py``, ``export.py``, ``scale.py``) without the dashes::

    [stage2]
    data = "data/v3"
    init = "data/runs/v3n/checkpoint.npz"
    batch-unit = "config"
    lr = 1.25e-4
    ema = 0.9998        # a flag such as mirror = true; widths as [64, 64, 64]

``--config FILE --stage NAME`` puts the section's settings before the
command line's own flags, so that those override them (a flag set to true
in the file cannot be unset). ``--stage`` may be left out of a file with one
section. Paths in a config are relative to the repository root, so a recipe
runs the same from any folder. Every key must be an option of the script
(:func:`expand` refuses any other, naming the file, section and key), and
the values go through the script's own parser and checks.

A training run records where its settings came from (:func:`expand`'s
recipe, in the checkpoint and in the exported ``model.json`` as
``training.recipe``): the file, its sha256, the section, its settings and
the command line that applied it.
"""

from __future__ import annotations

import argparse
import hashlib
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CONFIG_DIR = Path(__file__).resolve().parent / "configs"
#: Options that select a config; a config cannot set them.
OWN_OPTIONS = ("--config", "--stage")


class ConfigError(ValueError):
    """A config file that cannot be read, or a section or key the script does not have."""


def add_options(parser: argparse.ArgumentParser) -> None:
    """Adds ``--config`` and ``--stage`` to a script's parser."""
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help="apply the settings of a section of this TOML file (jax_train/configs/); "
        "flags on the command line override them",
    )
    parser.add_argument("--stage", default=None, metavar="NAME", help="the --config section (where it has several)")


def read_section(path: Path, stage: str | None) -> tuple[str, dict, str]:
    """(section name, its settings, sha256 of the file) of ``path``'s section ``stage``.

    Raises:
      ConfigError: unreadable file, a top-level key that is no section, or no
        such section (or no ``stage`` for a file of several).
    """
    try:
        raw = path.read_bytes()
        sections = tomllib.loads(raw.decode())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"{path}: cannot read config ({e})") from e
    loose = [key for key, value in sections.items() if not isinstance(value, dict)]
    if loose:
        raise ConfigError(f"{path}: {', '.join(loose)} outside a section; every setting belongs to a [stage]")
    if stage is None and len(sections) == 1:
        (stage,) = sections
    if stage not in sections:
        have = ", ".join(sections) or "none"
        want = "pick one with --stage" if stage is None else f"no section [{stage}]"
        raise ConfigError(f"{path}: {want} (sections: {have})")
    return stage, sections[stage], hashlib.sha256(raw).hexdigest()


def to_argv(parser: argparse.ArgumentParser, settings: dict, where: str) -> list[str]:
    """The command-line tokens of ``settings`` for ``parser``; relative paths under the repository root.

    Raises:
      ConfigError: naming ``where`` and a key that is no option of the
        parser, or a value of the wrong kind (a flag's must be true or false).
    """
    actions = {flag: action for action in parser._actions for flag in action.option_strings}
    tokens: list[str] = []
    for key, value in settings.items():
        flag = f"--{key}"
        action = actions.get(flag)
        if action is None or flag in OWN_OPTIONS or isinstance(action, argparse._HelpAction):
            raise ConfigError(f"{where}: {key!r} is not an option of {parser.prog}")
        if action.nargs == 0:  # a flag (store_true)
            if not isinstance(value, bool):
                raise ConfigError(f"{where}: {key} is a flag: true or false, not {value!r}")
            tokens += [flag] if value else []
            continue
        if isinstance(value, bool) or not isinstance(value, (str, int, float, list)):
            raise ConfigError(f"{where}: {key} = {value!r} is not a value of {flag}")
        if isinstance(value, list):
            value = ",".join(map(str, value))
        elif action.type is Path and not Path(value).is_absolute():
            value = REPO / value
        tokens += [flag, str(value)]
    return tokens


def shown(path: Path) -> str:
    """``path`` relative to the repository root where it lies inside, else as it is."""
    try:
        return str(path.resolve().relative_to(REPO))
    except ValueError:
        return str(path)


def expand(parser: argparse.ArgumentParser, argv: list[str]) -> tuple[list[str], dict | None]:
    """``argv`` with the settings of its ``--config FILE [--stage NAME]`` put before it, and the
    recipe to record: ``{"file", "sha256", "stage", "settings", "command_line"}`` (None without
    ``--config``).

    Raises:
      ConfigError: as :func:`read_section` and :func:`to_argv`, or ``--stage`` without ``--config``.
    """
    pre = argparse.ArgumentParser(add_help=False)
    add_options(pre)
    chosen, _ = pre.parse_known_args(argv)
    if chosen.config is None:
        if chosen.stage is not None:
            raise ConfigError("--stage picks a section of a --config file: give one")
        return argv, None
    stage, settings, sha256 = read_section(chosen.config, chosen.stage)
    tokens = to_argv(parser, settings, f"{chosen.config} [{stage}]")
    recipe = {
        "file": shown(chosen.config),
        "sha256": sha256,
        "stage": stage,
        "settings": settings,
        "command_line": list(argv),
    }
    return tokens + list(argv), recipe
