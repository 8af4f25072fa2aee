"""Errors as the command line says them: its flags where the library names keyword arguments.

A library message names the argument it is about first (``fpr: expected ...``) and offers a way
out by a keyword as a :class:`~swarmguard.errors.KeywordFix`; under a command the first becomes
the flag that sets it (``--fpr: expected ...``) and the second ``pass --overwrite``, or is left
out where no flag of the command sets that keyword.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from swarmguard.errors import SwarmguardError

__all__ = ["CommandFlag", "command_flags", "command_line_message"]

#: The argument(s) a message is about: ``name:``, ``a and b:`` or ``a, b and c:`` at its start.
_SUBJECT = re.compile(r"[a-z_][a-z0-9_]*(?:(?:, | and )[a-z_][a-z0-9_]*)*(?=: )")
_NAME = re.compile(r"[a-z_][a-z0-9_]*")


@dataclass(frozen=True)
class CommandFlag:
    """How a command line sets one keyword argument.

    Attributes:
        name: the option (``--overwrite``) or the argument's metavar (``SRC``).
        off: the option that turns a flag off (``--no-countermeasure``), if it has one.
        is_flag: the option takes no value.
    """

    name: str
    off: str | None = None
    is_flag: bool = False

    def setting(self, value: object) -> str | None:
        """What to type for ``keyword=value``, or None where this flag cannot say it."""
        if self.is_flag:
            return self.name if value is True else self.off if value is False else None
        if self.name.startswith("-"):
            return f"{self.name} {value}"
        return None


def command_flags(command: Any, aliases: Mapping[str, str] | None = None) -> dict[str, CommandFlag]:
    """The keyword arguments a command's parameters set, by the keyword's name.

    Args:
        command: the command as typer builds it (``typer.main.get_command(app)``, or one of
            its ``.commands``): its ``params`` are read.
        aliases: library keyword -> the command's parameter that feeds it, where the names
            differ (``{"learning_rate": "lr"}``).

    Raises:
        KeyError: an alias names a parameter the command does not have.

    Example:
        >>> import typer
        >>> from typing import Annotated
        >>> train = typer.Typer()
        >>> @train.command()
        ... def main(lr: Annotated[float, typer.Option()] = 0.1, fast: bool = False) -> None:
        ...     pass
        >>> flags = command_flags(typer.main.get_command(train), {"learning_rate": "lr"})
        >>> flags["learning_rate"].name, flags["fast"].setting(False)
        ('--lr', '--no-fast')
    """
    flags: dict[str, CommandFlag] = {}
    for parameter in command.params:
        if parameter.param_type_name == "option":
            flags[parameter.name] = CommandFlag(
                parameter.opts[0],
                parameter.secondary_opts[0] if parameter.secondary_opts else None,
                bool(parameter.is_flag),
            )
        else:
            flags[parameter.name] = CommandFlag(parameter.name.upper())
    for keyword, parameter_name in (aliases or {}).items():
        if parameter_name not in flags:
            raise KeyError(f"aliases: {command.name} has no parameter {parameter_name!r}")
        flags[keyword] = flags[parameter_name]
    return flags


def command_line_message(error: SwarmguardError, flags: Mapping[str, CommandFlag]) -> str:
    """``error``'s message with the command's flags for the keywords it names.

    Example:
        >>> from swarmguard.errors import DatasetError, KeywordFix
        >>> error = DatasetError("out: holds another dataset",
        ...                      fix=KeywordFix("overwrite", True, "to replace it"))
        >>> flags = {"out": CommandFlag("--out"), "overwrite": CommandFlag("--overwrite",
        ...                                                                 is_flag=True)}
        >>> command_line_message(error, flags)
        '--out: holds another dataset, or pass --overwrite to replace it'
        >>> command_line_message(error, {})
        'out: holds another dataset'
    """
    subject = _SUBJECT.match(error.message)
    message = error.message
    if subject is not None:
        said = _NAME.sub(
            lambda name: flags[name[0]].name if name[0] in flags else name[0], subject[0]
        )
        message = said + message[subject.end() :]
    fix = error.fix
    if fix is None or fix.keyword not in flags:
        return message
    setting = flags[fix.keyword].setting(fix.value)
    return message if setting is None else f"{message}, or pass {setting} {fix.purpose}"
