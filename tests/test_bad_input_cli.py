"""Bad input through the CLI, part 2 (issue 18; the corpus is listed in docs/reliability.md):
failed writes, stale results, corrupt detections, options checked before work, duplicate
marker ids, Ctrl-C, locks and progress in logs. Each case checks the exit code, the one-line
message (no traceback) and that no earlier result was lost or left to look current."""

import errno
import json
import os
import re
import shutil
from pathlib import Path

import pytest

import clothcap.progress as progress
import clothcap.stages.acquire as acquire_stage
from clothcap.detect import detections_path
from clothcap.pattern.patternfile import load_pattern, save_pattern
from clothcap.progress import PlainProgress
from clothcap.store.capture import open_capture
from clothcap.store.layout import frame_result_path, mesh_path
from clothcap.store.lock import capture_lock
from tests._cli_checks import _cli, _no_traceback, _outputs
from tests._tiny_capture import copy_capture, tiny_capture

pytestmark = pytest.mark.slow

#: A plain progress line (stderr not a terminal), e.g. "acquire: 3/12 frames (25%), ...".
PROGRESS = re.compile(r"^[a-z][\w ]*(: [\w ]+)?: \d+(/\d+)? \w+( \(\d+%\))?, [\d.]+ s/\w+")
#: A tqdm bar (synth's simulate and render bars still draw one in a log).
TQDM = re.compile(r"\d+%\|")


@pytest.fixture(scope="module")
def acquired(tmp_path_factory):
    """The tiny capture, acquired, meshed and exported (read-only: tests copy it)."""
    root = copy_capture(tiny_capture(12), tmp_path_factory.mktemp("acq") / "cap")
    for args in (("acquire", root), ("mesh", root, "--window", "4"), ("export", root)):
        result = _cli(*args)
        assert result.exit_code == 0, result.stderr
    return root


@pytest.fixture
def cap(acquired, tmp_path):
    """A private copy of the acquired capture, outputs included."""
    return Path(shutil.copytree(acquired, tmp_path / "cap"))


def _error(result, *names, code: int = 2) -> str:
    """The one error line of a failed command (progress lines aside); no traceback."""
    _no_traceback(result)
    assert result.exit_code == code, (result.exit_code, result.output, result.stderr)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip() and not PROGRESS.match(ln)]
    lines = [ln for ln in lines if not TQDM.search(ln)]
    assert len(lines) == 1 and lines[0].startswith("clothcap: "), lines
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    return lines[0]


def _everything(root: Path) -> dict:
    """Stage outputs and the capture's own files, by digest."""
    out = _outputs(root)
    for name in ("pattern.json", "calibration.toml", "capture.toml", "report.html"):
        if (root / name).exists():
            out[name] = (root / name).read_bytes()
    return out


def _full_disk(monkeypatch) -> None:
    """Every rename of a finished temporary file fails as on a full disk."""

    def replace(src, dst, *args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), src)

    monkeypatch.setattr(os, "replace", replace)


# --------------------------------------------------------------------------- write errors
@pytest.mark.parametrize(
    "command",
    [
        "acquire",
        "mesh",
        "export",
        "report",
        "report -o",
        "run",
        "pattern new",
        "pattern measure",
        "synth",
        "calibration convert",
    ],
)
def test_full_disk_is_one_line_naming_the_file_and_loses_nothing(
    cap, tmp_path, command, monkeypatch
):
    args = {
        "acquire": ("acquire", cap, "--force"),
        "mesh": ("mesh", cap, "--window", "4", "--force"),
        "export": ("export", cap),
        "report": ("report", cap),
        "report -o": ("report", cap, "-o", tmp_path / "r.html"),
        "run": ("run", cap, "--force", "--mesh-window", "4"),
        "pattern new": ("pattern", "new", "sheet", "-o", cap / "pattern.json"),
        "pattern measure": ("pattern", "measure", cap),
        "synth": (
            "synth",
            "drop",
            "-o",
            cap,
            "--n-frames",
            "1",
            "--cameras",
            "2",
            "--size",
            "64x48",
        ),
        "calibration convert": ("calibration", "convert", cap / "calibration.toml", cap / "c.yaml"),
    }[command]
    assert _cli("report", cap).exit_code == 0
    before = _everything(cap)
    _full_disk(monkeypatch)
    line = _error(_cli(*args), "cannot write", "No space left on device")
    path = Path(re.match(r"clothcap: error: cannot write (.*): No space", line)[1])
    assert ".tmp-" not in path.name and (path.is_relative_to(cap) or path.is_relative_to(tmp_path))
    monkeypatch.undo()
    if command == "synth":
        return  # replacing a synthetic capture removes its outputs first (tested below)
    assert _everything(cap) == before
    assert not list(cap.rglob(".*.tmp-*"))


@pytest.mark.parametrize(
    "command",
    ["export", "report -o", "pattern new", "synth", "calibration convert", "retarget run"],
)
def test_output_under_a_regular_file_is_one_line_before_any_work(cap, command):
    blocker = cap / "capture.toml"  # a regular file where a folder would have to be
    target = blocker / "sub" / "out"
    args = {
        "export": ("export", cap, "-o", f"{target}.usd"),
        "report -o": ("report", cap, "-o", f"{target}.html"),
        "pattern new": ("pattern", "new", "sheet", "-o", f"{target}.json"),
        "synth": ("synth", "drop", "-o", target),
        "calibration convert": (
            "calibration",
            "convert",
            cap / "calibration.toml",
            f"{target}.yaml",
        ),
        "retarget run": ("retarget", "run", cap, "--bvh", cap / "capture.toml", "--out", target),
    }[command]
    before = _everything(cap)
    _error(_cli(*args), "cannot write", target)
    assert _everything(cap) == before


def test_unwritable_system_paths_are_one_line(cap):
    for target in ("/proc/clothcap-test.json", "/sys/clothcap-test.json"):
        _error(_cli("pattern", "new", "sheet", "-o", target), f"cannot write {target}")
    _error(_cli("report", cap, "-o", "/proc/1/report.html"), "cannot write /proc/1/report.html")


# --------------------------------------------------------------------------- stale results
def test_synth_over_a_processed_capture_removes_everything_derived_from_it(cap):
    assert _cli("report", cap).exit_code == 0
    result = _cli(
        "synth", "drop", "-o", cap, "--n-frames", "2", "--cameras", "2", "--size", "64x48"
    )
    assert result.exit_code == 0, result.stderr
    for derived in ("detect", "correspond", "mesh", "export", "report.html", "timings.json"):
        assert not (cap / derived).exists(), derived
    _error(_cli("export", cap), mesh_path(cap), "run 'clothcap mesh")


def test_synth_waits_for_no_stage_it_would_pull_the_outputs_from(cap):
    before = _everything(cap)
    with capture_lock(cap):
        _error(_cli("synth", "drop", "-o", cap, "--n-frames", "1"), "another clothcap run")
    assert _everything(cap) == before


def _remeasure(root: Path) -> None:
    """A new measurement of the reference colours (the results no longer derive from it)."""
    p = load_pattern(root / "pattern.json")
    save_pattern(p.with_reference(p.reference_plane + 0.01, p.colour_sigma), root / "pattern.json")


@pytest.mark.parametrize("reader", ["mesh", "export", "report", "evaluate", "retarget basis"])
def test_results_of_an_older_pattern_are_refused_by_every_reader(cap, reader):
    _remeasure(cap)
    before = _everything(cap)
    args = {
        "mesh": ("mesh", cap, "--window", "4"),
        "export": ("export", cap),
        "report": ("report", cap),
        "evaluate": ("evaluate", cap),
        "retarget basis": ("retarget", "basis", cap, "--poses", "2"),
    }[reader]
    _error(
        _cli(*args),
        cap / "correspond",
        "another calibration, pattern or footage",
        "run 'clothcap acquire",
    )
    assert _everything(cap) == before


def test_run_recomputes_what_is_stale_and_then_every_reader_accepts_it(cap):
    _remeasure(cap)
    result = _cli("run", cap, "--mesh-window", "4")
    assert result.exit_code == 0, result.stderr
    assert "acquire: 12 frame(s) computed, 0 up to date" in result.output
    for args in (("export", cap), ("report", cap), ("evaluate", cap)):
        assert _cli(*args).exit_code == 0, args


def test_changed_image_makes_its_frame_stale_for_export(cap):
    image = cap / "footage" / open_capture(cap).camera_names[1] / "000005.png"
    image.write_bytes(image.read_bytes())  # new modification time: a new image as far as known
    os.utime(image, ns=(1, 1))
    _error(_cli("export", cap), "1 frame(s) (5)", "run 'clothcap acquire")
    assert _cli("acquire", cap).exit_code == 0
    assert _cli("export", cap).exit_code == 0  # the frame came out the same: mesh is current


def test_mesh_of_other_results_is_refused_by_export_and_report(cap):
    frame_result_path(cap, 6).unlink()  # the results changed since meshing
    before = _everything(cap)
    for args in (("export", cap), ("report", cap), ("retarget", "basis", cap, "--poses", "2")):
        _error(_cli(*args), mesh_path(cap), "run 'clothcap mesh")
    assert _everything(cap) == before
    assert _cli("mesh", cap, "--window", "4").exit_code == 0
    assert _cli("export", cap).exit_code == 0


# --------------------------------------------------------------------------- corrupt detections
def test_corrupt_detection_file_is_recomputed_by_acquire_and_named_by_report(cap):
    path = detections_path(cap, open_capture(cap).camera_names[0], 4)
    path.write_bytes(path.read_bytes()[:200])
    _error(_cli("report", cap), path, "run 'clothcap acquire")
    result = _cli("acquire", cap)
    assert result.exit_code == 0 and "1 frame(s) acquired, 11 already complete" in result.output
    assert _cli("report", cap).exit_code == 0
    path.write_bytes(b"")
    result = _cli("run", cap, "--mesh-window", "4")
    assert result.exit_code == 0, result.stderr
    assert "acquire: 1 frame(s) computed, 11 up to date" in result.output


# --------------------------------------------------------------------------- options first
def test_run_checks_its_options_before_any_stage(acquired, tmp_path):
    fresh = copy_capture(acquired, tmp_path / "fresh")  # inputs only
    result = _cli("run", fresh, "--format", "fbx")
    _no_traceback(result)
    assert result.exit_code == 2 and "'fbx' is not one of" in result.stderr
    _error(_cli("run", fresh, "--scheduler", "localhost:8786"), "tcp://HOST:PORT")
    _error(_cli("acquire", fresh, "--scheduler", "localhost:8786"), "tcp://HOST:PORT")
    _error(_cli("acquire", fresh, "--frames", "10:20"), "--frames")
    for stage in ("detect", "correspond", "mesh", "export", "timings.json"):
        assert not (fresh / stage).exists(), stage


# --------------------------------------------------------------------------- pattern
def test_pattern_with_a_duplicate_marker_id_is_refused_naming_the_file_and_id(cap):
    doc = json.loads((cap / "pattern.json").read_text())
    doc["markers"]["id"][7] = 6
    (cap / "pattern.json").write_text(json.dumps(doc))
    before = _outputs(cap)
    for args in (("acquire", cap), ("run", cap), ("export", cap)):
        _error(_cli(*args), cap / "pattern.json", "marker id 6 appears 2 times")
    assert _outputs(cap) == before


# --------------------------------------------------------------------------- interrupts, locks
def test_ctrl_c_exits_130_saying_a_rerun_resumes_and_it_does(acquired, tmp_path, monkeypatch):
    cap = copy_capture(acquired, tmp_path / "fresh")  # inputs only: nothing acquired yet
    real, calls = acquire_stage._acquire_frame, []

    def interrupted(*args):
        calls.append(args[1])
        if len(calls) == 5:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(acquire_stage, "_acquire_frame", interrupted)
    line = _error(_cli("run", cap, "--mesh-window", "4"), code=130)
    assert line == "clothcap: interrupted; rerun the same command to resume"
    monkeypatch.undo()
    result = _cli("run", cap, "--mesh-window", "4")
    assert result.exit_code == 0, result.stderr
    assert "acquire: 8 frame(s) computed, 4 up to date" in result.output  # the 4 it finished


def test_pattern_measure_waits_for_a_running_stage(cap):
    before = _everything(cap)
    with capture_lock(cap):
        _error(_cli("pattern", "measure", cap), "another clothcap run")
    assert _everything(cap) == before


# --------------------------------------------------------------------------- progress in logs
def test_acquire_and_run_print_plain_progress_lines_when_not_on_a_terminal(cap):
    result = _cli("acquire", cap, "--force")
    assert result.exit_code == 0
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("acquire: ")]
    assert lines and all(PROGRESS.match(ln) for ln in lines), result.stderr
    assert lines[-1].startswith("acquire: 12/12 frames (100%), ")
    assert "ETA" in lines[0] and "\r" not in result.stderr  # no tqdm bar
    result = _cli("run", cap, "--force", "--mesh-window", "4")
    assert result.exit_code == 0
    assert any(ln.startswith("acquire: 12/12 frames") for ln in result.stderr.splitlines())
    assert any(ln.startswith("mesh: smoothing: 3/3 windows") for ln in result.stderr.splitlines())


def test_plain_progress_prints_every_tenth_or_every_ten_seconds(monkeypatch, capsys):
    clock = [0.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: clock[0])
    bar = PlainProgress(1000, "acquire", "frame")
    for _ in range(250):  # 0.5 s a frame: a 10 % step (100 frames) takes 50 s
        clock[0] += 0.5
        bar.update()
    bar.close()
    lines = capsys.readouterr().err.splitlines()
    # every 10 s (20 frames), the 10 % steps among them
    assert [int(ln.split()[1].split("/")[0]) for ln in lines] == list(range(20, 260, 20)) + [250]
    assert lines[0] == "acquire: 20/1000 frames (2%), 0.50 s/frame, ETA 8m10s"
    assert lines[-1] == "acquire: 250/1000 frames (25%), 0.50 s/frame, ETA 6m15s"
