"""The command line's common behaviour: every command listed, bad input as one line, output folders made."""

import pytest

from bevnav.cli import main


def test_every_command_has_a_module_whose_help_is_the_top_level_line(capsys):
    """`bevnav --help` lists each command with HELPS' line (kept apart so it imports nothing);
    each command module must say the same, and its --help must build."""
    import importlib

    from bevnav.cli import COMMANDS, HELPS

    assert set(COMMANDS) == set(HELPS)
    for name, module in COMMANDS.items():
        assert importlib.import_module(f"bevnav.commands.{module}").HELP == HELPS[name], name
    assert main(["--help"]) == 0
    listing = " ".join(capsys.readouterr().out.split())
    assert all(name in listing for name in COMMANDS)


@pytest.mark.parametrize("argv, message", [
    (["eval", "--pretrained", "--num-envs", "0"], "--num-envs: must be >= 1, got 0"),
    (["eval", "--pretrained", "--max-steps", "0"], "--max-steps: must be >= 1, got 0"),
    (["reproduce", "table1", "--episodes", "0", "--dry-run"], "--episodes: must be >= 1, got 0"),
    (["reproduce", "table1", "--num-cpus", "0", "--dry-run"], "--num-cpus: must be >= 1, got 0"),
    (["reproduce", "table2", "--methods", "bevnav", "--out", "runs/memory", "--cloud-history", "2",
      "--history-stride", "0", "--dry-run"], "--history-stride: must be >= 1, got 0"),
])
def test_counts_out_of_range_are_one_line_errors(argv, message, capsys):
    assert main(argv) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"bevnav {argv[0]}: error: {message}"]


def test_output_paths_are_checked_before_the_work_and_their_folders_made(tmp_path, capsys):
    from bevnav.cli import UserError, output_paths

    output_paths(json=str(tmp_path / "a" / "b" / "out.json"), plot=None)
    assert (tmp_path / "a" / "b").is_dir()
    (tmp_path / "file").write_text("")
    with pytest.raises(UserError, match=r"--plot .*file/x.png: cannot make its folder"):
        output_paths(plot=str(tmp_path / "file" / "x.png"))
    assert main(["eval", "--pretrained", "--json", str(tmp_path)]) == 2  # refused before evaluating
    assert capsys.readouterr().err.strip() == f"bevnav eval: error: --json {tmp_path}: is a directory, not a file"


def test_a_file_that_cannot_be_read_is_one_line_naming_it(tmp_path, capsys):
    for run in ("a", "b"):
        (tmp_path / run / "eval" / "square-p0.json").mkdir(parents=True)  # a folder where a report should be
    assert main(["compare", str(tmp_path / "a"), "--vs", str(tmp_path / "b"), "--collision", "disc"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bevnav compare: error: ") and "square-p0.json" in err[0]


def test_a_cuda_device_without_cuda_is_one_line_in_eval_too(capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    assert main(["eval", "--pretrained", "--device", "cuda", "--episodes", "1"]) == 2
    assert capsys.readouterr().err.strip() == "bevnav eval: error: --device cuda: CUDA is not available on this machine"


def test_field_as_flag_names_the_option_typed_and_leaves_other_messages_alone():
    import argparse

    from bevnav.cli import field_as_flag

    args = argparse.Namespace(num_envs=0, max_episode_steps=0)  # a renamed field: its flag's attribute
    assert str(field_as_flag(ValueError("num_envs: must be >= 1, got 0"), args)) == "--num-envs: must be >= 1, got 0"
    renamed = field_as_flag(ValueError("max_steps: must be >= 1"), args, {"max_steps": "max_episode_steps"})
    assert str(renamed) == "--max-episode-steps: must be >= 1"
    assert str(field_as_flag(ValueError("sensor: unknown sensor 'x'"), args)) == "sensor: unknown sensor 'x'"
    assert str(field_as_flag(ValueError("no colon here"), args)) == "no colon here"
