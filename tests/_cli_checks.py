"""Checks shared by the bad-input corpus (tests/test_bad_input*.py): a command's one-line
error, its report of a skipped view or frame, and a digest of every stage output."""

import hashlib
from pathlib import Path

from click.testing import CliRunner

from clothcap.cli import main


def _cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _outputs(root: Path) -> dict:
    """Digest of every stage output file."""
    out = {}
    for stage in ("detect", "correspond", "mesh", "export"):
        for p in sorted((root / stage).rglob("*")):
            if p.is_file():
                out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _no_traceback(result) -> None:
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.output + result.stderr


def _one_line_error(result, *names) -> str:
    _no_traceback(result)
    assert result.exit_code == 2, (result.exit_code, result.output, result.stderr)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("clothcap: error: "), lines
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    return lines[0]


def _reported(result, frame: int, *words) -> str:
    _no_traceback(result)
    assert result.exit_code == 0, (result.output, result.stderr)
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith(f"clothcap: frame {frame}:")]
    assert lines, result.stderr
    for w in words:
        assert any(str(w) in ln for ln in lines), (w, lines)
    return lines[0]
