"""The bad-input suite's harness: every bad input gets one line naming the problem, no traceback.

Each module here is a table of cases (``pytest.mark.parametrize`` over ``Case`` rows) for one
entry point. A CLI case runs ``scenegrasp`` in-process (``cli.main``) with the file descriptors
captured, so Hydra's and the logger's output is seen as a user would see it.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import pytest

from scenegrasp import cli
from scenegrasp.config import CONFIG_DIR_ENV, ScenegraspError


@dataclass(frozen=True)
class CliOutcome:
    code: int
    out: str
    err: str

    @property
    def text(self) -> str:
        return self.out + self.err


@pytest.fixture
def isolated_cwd(tmp_path, monkeypatch, restore_logging) -> Iterator[None]:
    """A temp working folder (outputs/, data/ go there) and Hydra's logging undone after."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("SCENEGRASP_ROOT", raising=False)
    monkeypatch.delenv(CONFIG_DIR_ENV, raising=False)
    yield


@pytest.fixture
def run_cli(capfd, isolated_cwd):
    """``run_cli(*args) -> CliOutcome``: the exit status and what stdout/stderr showed."""

    def run(*args: str) -> CliOutcome:
        capfd.readouterr()
        code = cli.main(list(args))
        out, err = capfd.readouterr()
        return CliOutcome(code, out, err)

    return run


def assert_cli_refused(outcome: CliOutcome, code: int, names: Sequence[str]) -> str:
    """The run exited ``code`` with no traceback, and one line of its output names every one of
    ``names`` (the file or key, and the fix where given). Returns that line."""
    assert outcome.code == code, f"exit {outcome.code}, expected {code}:\n{outcome.text[-3000:]}"
    assert "Traceback" not in outcome.text, outcome.text[-3000:]
    lines = [ln for ln in outcome.text.splitlines() if all(n in ln for n in names)]
    assert lines, f"no single line names all of {list(names)}:\n{outcome.text[-3000:]}"
    return lines[0]


def assert_one_line_error(exc: BaseException, names: Sequence[str]) -> str:
    """``exc`` is the project's own error with a one-line message naming every one of ``names``."""
    assert isinstance(exc, ScenegraspError), f"{type(exc).__name__}: {exc}"
    message = str(exc).strip()
    assert "\n" not in message, message
    for name in names:
        assert name in message, f"{name!r} not in {message!r}"
    return message
