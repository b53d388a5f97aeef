"""The ``stt-env`` command line: every argument checked before anything runs (exit 2
naming it), help text with the valid names, list values for --set, outputs under out/."""
import argparse
import json

import pytest

from stt_apps import cli, compare
from stt_apps.cli import build_parser, main, parse_value


def _strict(text):
    return json.loads(text, parse_constant=lambda token: pytest.fail(f"non-strict JSON: {token}"))


@pytest.fixture
def no_episode(monkeypatch):
    """Fail the test if an episode starts (the checks must come first)."""
    def refuse(*a, **k):
        raise AssertionError("an episode ran before the arguments were checked")

    monkeypatch.setattr("stt_apps.evaluation.run_episode", refuse)
    monkeypatch.setattr(compare, "run_job", refuse)


@pytest.mark.parametrize("argv", [
    ["run", "--max-steps", "0"], ["run", "--max-steps", "-5"], ["run", "--seed", "-1"],
    ["run", "--fps", "0"], ["run", "--disturbance", "-1"], ["run", "--n-agents", "0"],
    ["compare", "--ns", "0"], ["compare", "--ns", "five"], ["compare", "--obstacles", "-1"],
    ["compare", "--workers", "0"], ["run", "--set", "novalue"],
])
def test_bad_numbers_exit_2_before_anything_runs(argv, no_episode, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert argv[1] in err                       # names the argument


@pytest.mark.parametrize("argv,message", [
    (["compare", "--seeds", "0"], "--seeds"),
    (["compare", "--seed-base", "-3"], "--seed-base"),
    (["compare", "--methods", "stt", "nope"], "unknown method"),
    (["compare", "--methods", "stt_literal"], "literal"),
    (["compare", "--conditions", "windy"], "unknown condition"),
    (["compare", "--scenario", "nope"], "unknown scenario"),
    (["compare", "--scenario", "swap_cube", "--ns", "5"], "fixed number of agents"),
    (["compare", "--scenario", "arena", "--obstacles", "8"], "fixed number of obstacles"),
    (["compare", "--scenario", "swap_circle", "--dims", "3"], "exists in [2] only"),
    (["compare", "--set", "n_agents=4"], "axes of the comparison"),
    (["compare", "--set", "no_such_keyword=1"], "no_such_keyword"),
    (["run", "--scenario", "swap_circle", "--dim", "3"], "exists in [2] only"),
    (["run", "--policy", "nope", "--no-video"], "nope"),
])
def test_bad_choices_exit_2_naming_them(argv, message, no_episode, capsys, tmp_path):
    if argv[0] == "run":
        argv = [*argv, "--out", str(tmp_path / "run")]
    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("command", ["run", "compare"])
def test_out_that_cannot_be_written_exits_2_before_the_episode(command, tmp_path, no_episode, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    argv = [command, "--out", str(blocker / "sub")]
    argv += ["--no-video", "--max-steps", "3"] if command == "run" else ["--quick", "--no-progress"]
    assert main(argv) == 2
    assert "--out" in capsys.readouterr().err


def test_every_option_has_help_and_the_valid_names():
    from policies import names
    from stt_env import scenarios

    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    for name, sub in subs.items():
        for action in sub._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, f"{name} {action.option_strings[0]} has no help"
    run_help, cmp_help = subs["run"].format_help(), subs["compare"].format_help()
    for scenario in scenarios.names():
        assert scenario in run_help and scenario in cmp_help
    for policy in names():
        assert policy in run_help
    for method in compare.METHODS:
        assert method in cmp_help
    for condition in compare.CONDITIONS:
        assert condition in cmp_help


@pytest.mark.parametrize("text,value", [
    ("3", 3), ("0.5", 0.5), ("[0.1,0.9]", [0.1, 0.9]), ("(0.7, 1.6)", [0.7, 1.6]), ("true", True),
    ("None", None), ("disc", "disc"), ("{'contact': 1}", {"contact": 1}), ("1e400", float("inf")),
])
def test_set_values_are_literals(text, value):
    assert parse_value(text) == value


def test_run_takes_list_values_and_writes_strict_json(tmp_path, capsys):
    out = tmp_path / "passage"
    assert main(["run", "--scenario", "narrow_passage", "--policy", "nominal", "--set", "social=[0.2,0.7]",
                 "--max-steps", "5", "--no-video", "--out", str(out)]) == 0
    summary = _strict((out / "summary.json").read_text())
    assert summary["summary"]["steps"] == 5
    assert summary["summary"]["min_clearance_obstacles"] != float("inf")   # strings, not Infinity
    capsys.readouterr()


def test_defaults_write_under_out_never_docs():
    parser = build_parser()
    run = parser.parse_args(["run"])
    cmp = parser.parse_args(["compare"])
    assert run.out == str(cli.RUN_OUT) and str(cli.RUN_OUT).startswith("out")
    assert cmp.out is None and str(compare.DEFAULT_OUT).startswith("out")


def test_compare_reaches_any_scenario(tmp_path, capsys):
    out = tmp_path / "circle"
    assert main(["compare", "--scenario", "swap_circle", "--quick", "--methods", "nominal",
                 "--conditions", "nominal", "--seeds", "1", "--no-progress", "--out", str(out)]) == 0
    data = _strict((out / "comparison.json").read_text())
    rec = data["records"][0]
    assert (rec["scenario"], rec["dim"], rec["n"], rec["obstacles"]) == ("swap_circle", 2, 8, 0)
    assert "`swap_circle`" in (out / "comparison.md").read_text()
    capsys.readouterr()


def test_scenario_axes_follow_the_scenario():
    def plan(*argv):
        return compare.plan_from_args(build_parser().parse_args(["compare", *argv]))

    crowd = plan("--scenario", "crowd")
    assert crowd.dims == (2, 3) and crowd.ns == (40,) and crowd.obstacles == (120,)
    assert plan("--scenario", "crowd", "--dims", "3", "--ns", "10", "--obstacles", "20").dims == (3,)
    cube = plan("--scenario", "swap_cube")
    assert cube.dims == (3,) and cube.ns == (8,) and cube.obstacles == (0,)
    full = plan()
    assert full.scenario == "random_swap" and full.obstacles == (0, 4, 8) and full.ns == (5, 10, 20)
    passage = plan("--scenario", "narrow_passage", "--set", "social_range=[0.05,0.95]")
    assert json.loads(passage.settings) == {"social_range": [0.05, 0.95]}
