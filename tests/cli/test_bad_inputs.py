"""Bad input through the command line: a one-line error, exit code 2, never a traceback.

Each case runs ``hil-fdi`` in this process (``gateway.cli.main``) on a file or an option that
is wrong, and checks that the command refuses it before any long work (no design run, no
simulation of more than a few seconds), with a message that names the field or the file and
what was expected. The cases of issue 17 come first, then the ones found by trying every
command's inputs.
"""

from __future__ import annotations

import errno
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from gateway.cli import main

REPO = Path(__file__).resolve().parents[2]

# A YAML file of nested aliases: 9 levels of 9 references, 9**9 (387 million) strings once
# expanded; what is built from it, or printed of it, must not expand it.
ALIAS_BOMB = "".join(
    f"{name}: &{name} [{', '.join([f'*{prev}'] * 9) if prev else ', '.join(['x'] * 9)}]\n"
    for prev, name in zip(["", *"abcdefgh"], "abcdefghi", strict=True)
)
CONFIG = "base: paper.yaml\n"
SCENARIO = "name: bad\nduration: 2.0\n"
AGENT = (
    "frame_period: 0.001\nagents:\n  - {id: 1, kind: EMA, parameters: paper,"
    " position_resolution: 1.0e-5, disturbance_bound: 0.01, reference_bandwidth_hz: 5%s}\n"
)
CANDUMP = "(1.000000) vcan0 7FF#00\n"  # one frame of an id the rig does not use


@dataclass(frozen=True)
class Files:
    """The case's directory (the working directory of the command, with the repository's
    design and thresholds in ``artifacts/``)."""

    root: Path

    def text(self, name: str, text: str | bytes) -> str:
        path = self.root / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
        return str(path)

    def design(self, edit: Callable[[dict[str, object]], object]) -> str:
        data = json.loads((self.root / "artifacts" / "design_discrete.json").read_text())
        edit(data)
        return self.text("design.json", json.dumps(data))

    def campaign(self, old: str, new: str) -> str:
        text = (REPO / "campaigns" / "three.yaml").read_text(encoding="utf-8")
        assert old in text, old
        return self.text("campaign.yaml", text.replace(old, new))


Argv = Callable[[Files], list[str]]


def config(extra: str) -> Argv:
    return lambda f: ["design", "--config", f.text("c.yaml", CONFIG + extra), "--out", "d.json"]


def config_file(text: str | bytes) -> Argv:
    return lambda f: ["design", "--config", f.text("c.yaml", text), "--out", "d.json"]


def scenario(text: str | bytes) -> Argv:
    return lambda f: ["simulate", "--scenario", f.text("s.yaml", text), "--out-dir", "out"]


def fault(entry: str) -> Argv:
    return scenario(f"{SCENARIO}faults: [{{{entry}}}]\n")


def calibrate(*options: str) -> Argv:
    return lambda f: ["calibrate", "--runs", "1", "--duration", "2", *options]


def campaign(old: str, new: str, *options: str) -> Argv:
    return lambda f: ["evaluate", f.campaign(old, new), "--out", "campaign", *options]


def replay_log(name: str, text: str | bytes, *options: str) -> Argv:
    return lambda f: ["replay", f.text(name, text), *options]


# (id, argv, what the error line must say)
CASES: list[tuple[str, Argv, list[str]]] = [
    # --- the list ------------------------------------------------------------------
    (
        "config-base-etc-passwd",
        config_file("base: /etc/passwd\n"),
        ["/etc/passwd", "expected a mapping of configuration fields", "got str"],
    ),
    ("scenario-duration-inf", scenario("name: s\nduration: .inf\n"), ["duration", "finite"]),
    (
        "scenario-duration-1e9",
        scenario("name: s\nduration: 1.0e9\n"),
        ["duration: expected a time in (0, 86400] s, got 1000000000.0"],
    ),
    (
        "scenario-duration-1e9-string",  # PyYAML reads 1e9 (no dot) as a string
        scenario("name: s\nduration: 1e9\n"),
        ["duration: expected a time in (0, 86400] s"],
    ),
    (
        "scenario-seed-negative",
        scenario(SCENARIO + "seed: -1\n"),
        ["seed: expected an integer >= 0"],
    ),
    ("calibrate-runs-0", calibrate("--runs", "0"), ["--runs", "expected an integer >= 1", "'0'"]),
    (
        "design-artifact-non-utf8",
        lambda f: ["simulate", "--design", f.text("d.json", b'{"format": "\xff"}')],
        ["d.json", "expected UTF-8 text, got byte 0xff"],
    ),
    (
        "thresholds-non-utf8",
        lambda f: ["simulate", "--thresholds", f.text("t.json", b"\xfe\xff{}")],
        ["t.json", "expected UTF-8 text, got byte 0xfe"],
    ),
    (
        "out-dir-is-a-file",
        lambda f: ["simulate", "--out-dir", f.text("taken", "a file")],
        ["taken", "expected a directory", "got a file"],
    ),
    (
        "out-dir-under-a-file",
        lambda f: ["simulate", "--out-dir", f.text("taken", "a file") + "/out"],
        ["taken/out", "cannot make the output directory"],
    ),
    (
        "config-alias-bomb",
        config_file(ALIAS_BOMB + "frame_period: *i\n"),
        # *i alone is 1 + 9 (1 + 9 (... (1 + 9) ...))) = (9**10 - 1) / 8 = 435,848,050 values;
        # the document: a..i, frame_period: *i, their 10 keys and the top mapping.
        ["c.yaml", "with its aliases expanded, got 926,177,115"],
    ),
    (
        "scenario-alias-bomb",
        scenario(ALIAS_BOMB + "duration: *i\n"),
        ["s.yaml", "aliases expanded"],
    ),
    (
        "config-recursive-alias",
        config_file("a: &a [*a]\n"),
        ["c.yaml", "got a recursive alias"],
    ),
    (
        "design-out-is-a-directory",
        lambda f: ["design", "--out", str(f.root)],
        ["expected a file name for the design artifact, got a directory"],
    ),
    (
        "config-unknown-key",
        config("frame_perod: 0.002\n"),
        ["c.yaml: config: unknown fields ['frame_perod']"],
    ),
    ("fault-size-nan", fault("agent: 1, kind: step, onset: 1.0, size: .nan"), ["size", "finite"]),
    ("fcc-cycles-negative", lambda f: ["fcc", "--cycles", "-5"], ["--cycles", "integer >= 1"]),
    (
        "replay-empty-log",
        replay_log("empty.log", ""),
        ["empty.log", "found none (the file is empty)"],
    ),
    (
        "replay-garbage-log",
        replay_log("garbage.log", "hello world\nnot a frame\n"),
        ["garbage.log", "expected CAN frames, found none (2 unreadable lines"],
    ),
    # --- found by trying each command's inputs ---------------------------------------------
    ("config-non-utf8", config_file(b"frame_period: 0.001\n\xff\n"), ["c.yaml", "UTF-8"]),
    ("config-nested-too-deeply", config_file("a: " + "[" * 5000 + "]" * 5000), ["nested"]),
    (
        "config-yaml-syntax",
        config_file("frame_period: [0.001\nagents: x\n"),
        ["c.yaml: not valid YAML at line"],
    ),
    ("config-non-string-key", config("yes: 1\n"), ["unknown fields ['True']"]),
    ("config-frame-period-inf", config("frame_period: .inf\n"), ["frame_period", "finite"]),
    (
        "config-frame-period-tiny",
        config("frame_period: 1.0e-12\n"),
        ["frame_period: expected a period in [0.0001, 1] s, got 1e-12"],
    ),
    (
        "config-paper-unknown-key",
        config("paper: {alpah: 1}\n"),
        ["paper: unknown fields ['alpah']"],
    ),
    ("config-base-not-a-name", config_file("base: [1, 2]\n"), ["base: expected the name"]),
    ("config-agent-id-huge", config_file(AGENT.replace("id: 1", "id: 100000")), ["id: expected"]),
    ("config-topology-key", config("topology: {x: [1]}\n"), ["topology: expected agent ids"]),
    ("scenario-non-utf8", scenario(b"name: \xff\nduration: 2\n"), ["s.yaml", "UTF-8"]),
    (
        "scenario-unknown-key",
        scenario(SCENARIO + "sede: 3\n"),
        ["scenario: unknown fields ['sede']"],
    ),
    ("scenario-too-short", scenario("name: s\nduration: 1.0e-9\n"), ["at least one frame period"]),
    ("scenario-faults-not-a-list", scenario(SCENARIO + "faults: 5\n"), ["faults: expected a list"]),
    ("fault-onset-nan", fault("agent: 1, kind: step, onset: .nan, size: 0.3"), ["onset", "finite"]),
    (
        "fault-ramp-time-nan",
        fault("agent: 1, kind: ramp, onset: 1.0, size: 0.3, ramp_time: .nan"),
        ["ramp_time", "finite"],
    ),
    ("fault-end-nan", fault("agent: 1, kind: step, onset: 1.0, size: 0.3, end: .nan"), ["end"]),
    ("fault-agent-9", fault("agent: 9, kind: step, onset: 1.0, size: 0.3"), ["agents [9]"]),
    (
        "commands-agent-key",
        scenario(SCENARIO + "commands: {x: [{amplitude: 1, frequency_hz: 1}]}\n"),
        ["commands: expected agent ids 1..255 as keys, got 'x'"],
    ),
    (
        "commands-agent-9",
        scenario(SCENARIO + "commands: {9: [{amplitude: 1, frequency_hz: 1}]}\n"),
        ["commands: agents [9] are not in the system"],
    ),
    (
        "commands-unknown-key",
        scenario(SCENARIO + "commands: {1: [{amplitude: 1, frequency_hz: 1, phse: 1}]}\n"),
        ["commands.1[0]: unknown fields ['phse']"],
    ),
    (
        "commands-frequency-negative",
        scenario(SCENARIO + "commands: {1: [{amplitude: 1, frequency_hz: -1}]}\n"),
        ["frequency_hz: expected a finite frequency >= 0 Hz, got -1.0"],
    ),
    (
        "admissible-unknown-key",
        scenario(SCENARIO + "admissible: {command_amplitud: 2}\n"),
        ["admissible: unknown fields ['command_amplitud']"],
    ),
    (
        "admissible-band-inf",
        scenario(SCENARIO + "admissible: {command_band_hz: [0.1, .inf]}\n"),
        ["command_band_hz[1]", "finite"],
    ),
    ("calibrate-duration-inf", calibrate("--duration", "inf"), ["--duration", "(0, 86400]"]),
    ("calibrate-duration-1e9", calibrate("--duration", "1e9"), ["--duration", "(0, 86400]"]),
    (
        "calibrate-runs-1e6",
        calibrate("--runs", "1000000"),
        ["duration x runs: expected at most 100,000,000 samples"],
    ),
    ("calibrate-warmup-nan", calibrate("--warmup", "nan"), ["--warmup", "'nan'"]),
    ("calibrate-seed-base-negative", calibrate("--seed-base", "-1"), ["--seed-base", ">= 0"]),
    ("calibrate-out-is-a-directory", calibrate("--out", "."), ["got a directory"]),
    (
        "calibrate-out-under-a-file",
        lambda f: ["calibrate", "--out", f.text("taken", "a file") + "/t.json"],
        ["taken: expected a directory for the thresholds file t.json, got a file"],
    ),
    (
        "simulate-validation-runs-negative",
        lambda f: ["simulate", "--validation-runs", "-1"],
        ["--validation-runs", ">= 0"],
    ),
    (
        "simulate-validation-seed-base-negative",
        lambda f: ["simulate", "--validation-seed-base", "-5"],
        ["--validation-seed-base", ">= 0"],
    ),
    (
        "design-artifact-nested-too-deeply",
        lambda f: ["simulate", "--design", f.text("d.json", "[" * 100_000 + "]" * 100_000)],
        ["d.json", "nested too deeply"],
    ),
    (
        "design-artifact-gateways-not-a-list",
        lambda f: ["simulate", "--design", f.design(lambda d: d.update(gateways=5))],
        ["gateways: expected a list of designs, got 5"],
    ),
    ("fcc-cycles-0", lambda f: ["fcc", "--cycles", "0"], ["--cycles", "integer >= 1"]),
    ("fcc-start-delay-nan", lambda f: ["fcc", "--start-delay", "nan"], ["--start-delay"]),
    ("fcc-bitrate-negative", lambda f: ["fcc", "--bitrate", "-1"], ["--bitrate"]),
    (
        "ecu-idle-timeout-negative",
        lambda f: ["ecu", "--agent", "1", "--idle-timeout", "-1"],
        ["--idle-timeout", "> 0"],
    ),
    (
        "gateway-idle-timeout-nan",
        lambda f: ["gateway", "--agent", "1", "--idle-timeout", "nan"],
        ["--idle-timeout"],
    ),
    (
        "gateway-deadline-cycles-0",
        lambda f: ["gateway", "--agent", "1", "--deadline-cycles", "0"],
        ["--deadline-cycles", ">= 1"],
    ),
    (
        "gateway-record-under-a-file",
        lambda f: ["gateway", "--agent", "1", "--record", f.text("taken", "a file")],
        ["taken", "expected a directory for the recording directory"],
    ),
    ("bench-cycles-0", lambda f: ["bench", "--cycles", "0"], ["--cycles", ">= 1"]),
    ("bench-cycles-negative", lambda f: ["bench", "--cycles", "-5"], ["--cycles", ">= 1"]),
    ("sweep-time-limit-negative", lambda f: ["sweep", "--time-limit", "-1"], ["--time-limit"]),
    ("sweep-time-limit-nan", lambda f: ["sweep", "--time-limit", "nan"], ["--time-limit"]),
    ("sweep-alphas-empty", lambda f: ["sweep", "--alphas", ","], ["--alphas"]),
    ("sweep-agents-not-numbers", lambda f: ["sweep", "--agents", "x"], ["--agents", "'x'"]),
    ("design-alpha-nan", lambda f: ["design", "--method", "paper", "--alpha", "nan"], ["--alpha"]),
    ("replay-non-utf8-log", replay_log("bin.log", b"\xff\xfe\x00\x01\n"), ["found none"]),
    ("replay-garbage-asc", replay_log("garbage.asc", "hello\n"), ["garbage.asc", "found none"]),
    ("replay-garbage-blf", replay_log("garbage.blf", b"LOGG\x00garbage"), ["found none"]),
    (
        "replay-foreign-frames-only",
        replay_log("foreign.log", CANDUMP * 2, "--out", "replayed.log"),
        ["foreign.log", "got 2 frames and no cycle to diagnose"],
    ),
    (
        "replay-record-under-a-file",
        lambda f: ["replay", f.text("one.log", CANDUMP), "--record", f.text("taken", "x")],
        ["taken", "expected a directory"],
    ),
    (
        "replay-scenario-duration-inf",
        lambda f: [
            "replay",
            f.text("one.log", CANDUMP),
            "--out",
            "replayed.log",
            "--scenario",
            f.text("s.yaml", "name: s\nduration: .inf\n"),
        ],
        ["duration", "finite"],
    ),
    ("evaluate-workers-0", campaign("name: three", "name: three", "--workers", "0"), ["--workers"]),
    ("evaluate-non-utf8", lambda f: ["evaluate", f.text("k.yaml", b"name: \xff\n")], ["UTF-8"]),
    ("evaluate-duration-inf", campaign("duration: 20.0", "duration: .inf"), ["duration"]),
    (
        "evaluate-duration-1e9",
        campaign("duration: 20.0", "duration: 1.0e9"),
        ["duration: expected a time in (0, 86400] s"],
    ),
    (
        "evaluate-seed-negative",
        campaign("faults: {first: 1", "faults: {first: -1"),
        ["seeds.faults.first: expected a seed >= 0, got -1"],
    ),
    (
        "evaluate-seed-count-huge",
        campaign("first: 5000, count: 1440", "first: 5000, count: 1000000000"),
        ["seeds.validation.count: expected 1..100,000 seeds"],
    ),
    ("evaluate-size-nan", campaign("[0.003, 0.01, 0.03, 0.1]", "[.nan]"), ["sizes[0]", "finite"]),
    (
        "evaluate-ramp-time-negative",
        campaign("ramp_time: 2.0", "ramp_time: -2.0"),
        ["faults[1].ramp_time: expected a finite number > 0, got -2.0"],
    ),
    (
        "evaluate-fault-duration-negative",
        campaign("onset: 5.0 ", "fault_duration: -1.0\nonset: 5.0 "),
        ["fault_duration: expected a time > 0 s, got -1.0"],
    ),
    (
        "evaluate-agent-not-in-system",
        campaign("methods:", "agents: [9]\nmethods:"),
        ["agents: [9] are not agents of the system"],
    ),
    (
        "evaluate-batch-too-large",
        # A batch of 40 calibration runs of 900 s: 108 M samples.
        campaign(
            "first: 1000, count: 1440, duration: 61.0", "first: 1000, count: 80, duration: 900.0"
        ),
        ["seeds.calibration: expected at most 100,000,000 samples"],
    ),
    ("evaluate-name-a-path", campaign("name: three", "name: ../../x"), ["name: expected letters"]),
    (
        "evaluate-out-is-a-file",
        lambda f: ["evaluate", f.campaign("name: three", "name: three"), "--out", f.text("t", "")],
        ["expected a directory", "got a file"],
    ),
]


@pytest.fixture
def files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Files:
    shutil.copytree(REPO / "artifacts", tmp_path / "artifacts")
    monkeypatch.chdir(tmp_path)  # artifacts/, runs/ and the default outputs are here
    return Files(tmp_path)


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``hil-fdi argv``: its exit code and stderr (argparse's usage errors exit)."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, err


@pytest.mark.parametrize(("argv", "expected"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_that_says_what_was_expected(
    argv: Argv, expected: list[str], files: Files, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = run(argv(files), capsys)
    assert code == 2, err
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1, err
    assert len(lines[0]) < 400, lines[0]  # never the expansion of an alias bomb
    for text in expected:
        assert text in lines[0], (text, lines[0])


def test_a_full_disk_while_writing_the_thresholds_leaves_the_old_file(
    files: Files, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    target = files.root / "t.json"
    target.write_text("the old file")

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("gateway.store.artifacts.os.fsync", full)
    code, err = run(["calibrate", "--runs", "1", "--duration", "2", "--out", str(target)], capsys)
    assert code == 2
    assert err.strip().splitlines()[-1] == (
        f"hil-fdi calibrate: error: {target}: cannot write (No space left on device)"
    )
    assert target.read_text() == "the old file"
    assert sorted(p.name for p in files.root.iterdir()) == ["artifacts", "t.json"]


def test_a_directory_refused_by_permission_is_named(
    files: Files, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def refused(self: Path, *args: object, **kwargs: object) -> None:
        raise PermissionError(errno.EACCES, "Permission denied", str(self))

    monkeypatch.setattr(Path, "mkdir", refused)
    code, err = run(["simulate", "--out-dir", "out"], capsys)
    assert code == 2
    assert err.strip().splitlines()[-1] == (
        "hil-fdi simulate: error: out: cannot make the output directory (--out-dir)"
        " (Permission denied)"
    )


def test_an_os_error_late_in_a_command_is_one_line_with_its_path(
    files: Files, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The disk fills up while simulate writes its figures (matplotlib's own write).
    def full(self: object, path: object, *args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr("matplotlib.figure.Figure.savefig", full)
    scenario = files.text("s.yaml", SCENARIO)
    code, err = run(
        ["simulate", "--scenario", scenario, "--validation-runs", "0", "--out-dir", "out"], capsys
    )
    assert code == 2
    assert err.strip().splitlines()[-1] == (
        "hil-fdi simulate: error: out/residuals_agent1.png: No space left on device"
    )
