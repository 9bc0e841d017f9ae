"""One error hierarchy for vgpi: every message names the file, the record and what is wrong."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class Problem:
    """One thing wrong with one record of one file."""

    file: str
    record: str | int | None
    message: str

    def __str__(self) -> str:
        where = self.file if self.record is None else f"{self.file}: record {self.record}"
        return f"{where}: {self.message}"


class VgpiError(Exception):
    """Base class of every error vgpi raises on a user's input."""


class FormatError(VgpiError):
    """A file is not in the format it claims to be."""

    def __init__(self, file: str, record: str | int | None, message: str) -> None:
        self.problem = Problem(str(file), record, message)
        super().__init__(str(self.problem))


class UnsafeFileError(FormatError):
    """A pickle asked to import or call code; it was refused and nothing ran."""


class DataError(VgpiError, ValueError):
    """A value handed to the data model has the wrong shape, type or range."""


class ValidationError(VgpiError):
    """One or more problems found while checking a dataset; all of them are listed."""

    def __init__(self, problems: Iterable[Problem]) -> None:
        self.problems = list(problems)
        if len(self.problems) == 1:
            super().__init__(str(self.problems[0]))
        else:  # the message stays bounded; the CLI prints the list (50 lines and a count)
            lines = "\n".join(str(p) for p in self.problems[:50])
            more = len(self.problems) - 50
            tail = f"\n... and {more} more" if more > 0 else ""
            super().__init__(f"{len(self.problems)} problems found:\n{lines}{tail}")


class ChecksumError(ValidationError):
    """A file's sha256 or row count does not match the manifest."""


class ModelError(VgpiError):
    """A user's model raised, or answered something that is not one box per instruction."""


class UnknownNameError(VgpiError, KeyError):
    """A name looked up in a registry is unknown; the message lists close and known names."""

    def __init__(self, kind: str, name: str, known: Iterable[str]) -> None:
        import difflib

        known = sorted(known)
        close = difflib.get_close_matches(name, known, n=3)
        hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
        self.message = f"unknown {kind} {name!r}.{hint} Known: {', '.join(known)}"
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message


def raise_or_collect(problem: Problem, problems: list[Problem] | None) -> None:
    """Raise `problem` as a FormatError, or append it when the caller collects every problem."""
    if problems is None:
        raise FormatError(problem.file, problem.record, problem.message)
    problems.append(problem)
