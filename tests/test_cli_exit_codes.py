"""The exit-code contract of main(): 2 with one line for user errors (TpmError, a path that
cannot be read or written), 70 with one line and a saved traceback for a bug, 143 on SIGTERM."""

import json
import os
import signal

import pytest

from tpmgen import cli


def _handler(exc):
    def run(args):
        raise exc
    return run


def _main_with(monkeypatch, exc, capsys):
    monkeypatch.setattr(cli, "_cmd_rig_show", _handler(exc))
    rc = cli.main(["rig", "show"])
    return rc, capsys.readouterr()


def test_a_bug_is_exit_70_with_the_traceback_saved(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("TPMGEN_CRASH_DIR", str(tmp_path / "crashes"))
    rc, out = _main_with(monkeypatch, ZeroDivisionError("float division by zero"), capsys)
    assert rc == cli.EXIT_INTERNAL == 70
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and "internal error" in lines[0] and "ZeroDivisionError" in lines[0]
    saved = list((tmp_path / "crashes").iterdir())
    assert len(saved) == 1 and str(saved[0]) in lines[0]
    text = saved[0].read_text()
    assert "Traceback" in text and "ZeroDivisionError" in text
    assert "Traceback" not in out.err


def test_memory_error_is_internal_not_a_traceback(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("TPMGEN_CRASH_DIR", str(tmp_path))
    rc, out = _main_with(monkeypatch, MemoryError(), capsys)
    assert rc == 70 and len(out.err.strip().splitlines()) == 1


def test_an_unwritable_path_is_exit_2_naming_it(monkeypatch, capsys):
    rc, out = _main_with(monkeypatch, PermissionError(13, "Permission denied", "/some/where.png"), capsys)
    assert rc == 2 and out.err.strip() == "tpmgen: error: /some/where.png: Permission denied"


def test_a_multi_line_message_is_one_line(monkeypatch, capsys):
    from tpmgen.errors import TpmError

    rc, out = _main_with(monkeypatch, TpmError("first\nsecond\n" + "x" * 5000), capsys)
    lines = out.err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and len(lines[0]) <= cli.MAX_MESSAGE_CHARS + 20


def test_sigterm_unwinds_to_143(monkeypatch, capsys):
    def handler(args):
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("not reached")

    monkeypatch.setattr(cli, "_cmd_rig_show", handler)
    before = signal.getsignal(signal.SIGTERM)
    assert cli.main(["rig", "show"]) == 143
    assert "terminated" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGTERM) == before


def test_verify_progress_on_stderr_and_none_under_json(monkeypatch, capsys):
    from tpmgen.targets import build as targets

    def fake_verify(target, rig, precision, cases=10000, progress=None):
        for i, stage in enumerate(("ik", "fk", "flow", "rpa_deriv", "rpa_FG", "plant")):
            if progress:
                progress(i, 6, stage)
        return {"target": target, "precision": precision, "cases": cases, "max_abs_err": 0.0,
                "max_rel_err": 0.0, "passed": True, "signals": []}

    monkeypatch.setattr(targets, "verify", fake_verify)
    assert cli.main(["verify", "--precision", "double", "--cases", "10"]) == 0
    err = capsys.readouterr().err
    assert "verify host double" in err and "rpa_FG (4/6 stages" in err
    assert cli.main(["verify", "--precision", "double", "--cases", "10", "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and json.loads(captured.out)["passed"] is True


@pytest.mark.parametrize("argv", [["verify", "--cases", "0"], ["verify", "--cases", "1000000000000"],
                                  ["robustness", "--jobs", "0"], ["robustness", "--seed", "-1"],
                                  ["simulate", "square", "--seed", "-3"], ["pick-place", "--runs", "0"]])
def test_limits_are_usage_errors(argv, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("tpmgen ")
