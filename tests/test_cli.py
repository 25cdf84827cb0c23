"""The command line as a whole: built-in scenario names, help that works without the options
a subcommand needs, every option documented, one line per error, --version."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from archipel import __version__
from archipel.cli.main import COMMANDS, main
from archipel.shared.errors import InputError
from archipel.shared.scenario.catalog import builtin_names, builtin_scenarios, resolve_scenario

ROOT = Path(__file__).resolve().parents[1]


def _invoke(*args: str) -> click.testing.Result:
    return CliRunner().invoke(main, list(args))


def _commands() -> list[tuple[list[str], click.Command]]:
    """Every command and subcommand with its words after `archipel`."""
    ctx = click.Context(main)
    out = []
    for name in COMMANDS:
        cmd = main.get_command(ctx, name)
        assert cmd is not None
        out.append(([name], cmd))
        if isinstance(cmd, click.Group):
            out += [([name, sub], c) for sub, c in cmd.commands.items()]
    return out


def test_builtin_names_resolve_to_the_packaged_files_and_paths_stay_paths(tmp_path):
    assert {"paper", "contested"} <= set(builtin_names())
    assert resolve_scenario("paper") == ROOT / "scenarios" / "paper.toml"
    own = tmp_path / "paper"  # a file of that name wins: it is what the user points at
    own.write_text("")
    assert resolve_scenario(own) == own
    assert resolve_scenario("results/missing.toml") == Path("results/missing.toml")
    with pytest.raises(InputError, match="unknown scenario 'papr': the built-in ones are"):
        resolve_scenario("papr")
    assert all(s.description and s.path.is_file() for s in builtin_scenarios())


def test_an_unknown_scenario_name_is_one_line_naming_the_builtin_ones():
    res = _invoke("solve", "papr", "--quiet")
    assert res.exit_code == 2
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("error: unknown scenario 'papr'")
    assert all(name in res.stderr for name in builtin_names())


def test_scenarios_lists_the_builtin_ones():
    res = _invoke("scenarios")
    assert res.exit_code == 0
    names = [line.split()[0] for line in res.stdout.splitlines()]
    assert names == builtin_names()
    rows = json.loads(_invoke("scenarios", "--json").stdout)
    assert [r["name"] for r in rows] == builtin_names()
    assert all(r["description"] in res.stdout for r in rows)


def test_version():
    for flag in ("--version", "-V"):
        res = _invoke(flag)
        assert res.exit_code == 0 and res.stdout == f"archipel, version {__version__}\n"


def test_every_help_works_alone_and_documents_every_option_with_examples():
    for words, cmd in _commands():
        res = _invoke(*words, "--help")
        assert res.exit_code == 0, (words, res.output)
        assert "Example" in res.stdout, words
        for p in cmd.params:
            if isinstance(p, click.Option) and p.name != "help":
                assert p.help, (words, p.name)
                if p.is_flag and not p.secondary_opts:
                    assert p.show_default == "off", (words, p.name)


def test_a_short_option_means_the_same_on_every_command_that_has_it():
    meaning = {"-o": {"out", "output"}, "-q": {"quiet"}, "-v": {"verbose"}, "-h": {"help"}}
    seen: dict[str, set[str]] = {k: set() for k in meaning}
    for words, cmd in _commands():
        longs = {o for p in cmd.params if isinstance(p, click.Option) for o in p.opts}
        for p in cmd.params:
            if not isinstance(p, click.Option):
                continue
            for short in (o for o in p.opts if len(o) == 2 and o in meaning):
                name = next(o for o in p.opts if o.startswith("--"))[2:]
                assert name in meaning[short], (words, short, name)
                seen[short].add(words[0])
        for short, names in meaning.items():  # the long option is there: so is the short one
            if short != "-h" and any(f"--{n}" in longs for n in names):
                assert any(short in p.opts for p in cmd.params if isinstance(p, click.Option)), (
                    words,
                    short,
                )
    assert {"run", "solve", "coordinator", "record", "replay", "experiment"} <= seen["-o"]
    assert {"run", "solve", "coordinator", "record", "island", "experiment"} <= seen["-q"]


def test_replay_json_names_the_problem_and_export_names_the_flag(tmp_path):
    from support.recorded_log import build_log

    log = tmp_path / "r.mcap"
    build_log(log)
    res = _invoke("replay", str(log), "--json", "--no-plots")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["problem"] == "DTLZ2" and summary["stopped_because"] is None
    assert summary["objectives"]["derived"] == {}  # DTLZ2: no objective repeats another
    (tmp_path / "m.mcap").write_bytes(b"")
    res = _invoke("replay", str(log), "--no-plots", "--export-json", str(tmp_path / "m.mcap"))
    assert res.exit_code == 2 and "exists (give --force to overwrite it)" in res.stderr
    res = _invoke(
        "replay", str(log), "--no-plots", "--export-json", str(tmp_path / "m.mcap"), "--force"
    )
    assert res.exit_code == 0 and "JSON mirror" in res.stdout


def test_ctl_subcommands_need_connect_and_run_only_when_they_run():
    res = _invoke("ctl", "status")
    assert res.exit_code == 2 and res.stderr.startswith("error: missing option --connect")
    res = _invoke("ctl", "--connect", "tcp/127.0.0.1:1", "pause")
    assert res.exit_code == 2 and res.stderr.startswith("error: missing option --run")
    res = _invoke("ctl", "--connect", "nowhere", "--run", "r", "stop")
    assert res.exit_code == 2 and "not of the form tcp/HOST:PORT" in res.stderr


def _loading(pid: int) -> bool:
    """True once the process maps a compiled module (the interpreter's own start maps none;
    archipel's entry point handles SIGINT before it imports the first)."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False
    return "lib-dynload" in maps or "site-packages" in maps


@pytest.mark.timeout(300)
def test_a_ctrl_c_while_a_command_loads_exits_130_in_one_line(tmp_path):
    commands = [
        ["ctl", "--connect", "tcp/127.0.0.1:9", "--run", "x", "status"],
        [
            "solve",
            "--problem",
            "dtlz2",
            "--generations",
            "100000",
            "--out",
            str(tmp_path),
            "--quiet",
        ],
    ]
    for args in commands:
        for delay in (0.0, 0.05, 0.15, 0.3, 0.5):  # after the first compiled module is loaded
            p = subprocess.Popen(
                [sys.executable, "-m", "archipel", *args],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            deadline = time.monotonic() + 60
            while not _loading(p.pid) and p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.001)
            time.sleep(delay)
            p.send_signal(signal.SIGINT)
            out, err = p.communicate(timeout=60)
            where = f"archipel {args[0]}, SIGINT {delay} s into loading"
            assert p.returncode == 130, f"{where}: exit {p.returncode}\n{err[-2000:]}"
            assert "Aborted!" not in err and "Traceback" not in err, f"{where}:\n{err[-2000:]}"
