"""The evaluation of a run folder with damaged files: a one-line error or a named fallback."""

from __future__ import annotations

import shutil
import zipfile

import pytest

from agents.evaluate import main

from .conftest import SHORT


@pytest.fixture
def run_copy(sac_run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(sac_run, copy)
    return copy


def _truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def test_damaged_best_model_falls_back_to_the_final_one(run_copy, tmp_path, capsys):
    _truncate(run_copy / "best_model.zip")
    summary = main([str(run_copy), "--episodes", "1", "--no-plots", "-o", str(tmp_path / "e"),
                    *SHORT])
    assert summary["episodes"] == 1
    assert "best_model.zip is damaged" in capsys.readouterr().out


def test_damaged_final_model_falls_back_to_the_newest_checkpoint(run_copy, tmp_path, capsys):
    _truncate(run_copy / "Formation6DOF-v0.zip")
    main([str(run_copy), "--load", "final", "--episodes", "1", "--no-plots",
          "-o", str(tmp_path / "e"), *SHORT])
    out = capsys.readouterr().out
    assert "Formation6DOF-v0.zip is damaged" in out and "rl_model_400_steps.zip" in out


@pytest.mark.parametrize(("content", "message"), [
    ("", "args.yml: the file is empty"),
    ("algo: [x\n", "args.yml: not valid YAML"),
    ("algo: dqn\nenv: Formation6DOF-v0\n", "field algo is 'dqn', not one of"),
])
def test_bad_args_yml_is_one_line(run_copy, tmp_path, content, message):
    (run_copy / "manifest.json").unlink()  # a run from before manifests: the parser's errors
    (run_copy / "args.yml").write_text(content)
    with pytest.raises(SystemExit) as exc:
        main([str(run_copy), "--episodes", "1", "--no-plots", "-o", str(tmp_path / "e")])
    text = str(exc.value)
    assert message in text and "\n" not in text, text


def test_damaged_checkpoint_is_named(run_copy, tmp_path):
    _truncate(run_copy / "rl_model_200_steps.zip")
    with pytest.raises(SystemExit, match=r"rl_model_200_steps\.zip is damaged"):
        main([str(run_copy), "--load", "200", "--episodes", "1", "--no-plots",
              "-o", str(tmp_path / "e")])


@pytest.mark.parametrize("name", ["args.yml", "config.yml", "best_model_vecnormalize.pkl"])
def test_a_file_that_differs_from_the_manifest_is_refused_before_unpickling(run_copy, tmp_path,
                                                                            name):
    path = run_copy / name
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size, other content: only the hash can tell
    path.write_bytes(bytes(data))
    with pytest.raises(SystemExit) as exc:
        main([str(run_copy), "--episodes", "1", "--no-plots", "-o", str(tmp_path / "e"), *SHORT])
    text = str(exc.value)
    assert name in text and "SHA-256 differs from manifest.json" in text and "\n" not in text


def test_a_swapped_model_zip_is_refused(run_copy, tmp_path):
    """A valid zip that is not the one the trainer wrote (the zip's own checks pass)."""
    with zipfile.ZipFile(run_copy / "best_model.zip", "a") as zf:
        zf.writestr("extra.txt", "not the trainer's")
    with pytest.raises(SystemExit, match=r"best_model\.zip: .*manifest\.json"):
        main([str(run_copy), "--episodes", "1", "--no-plots", "-o", str(tmp_path / "e"), *SHORT])
