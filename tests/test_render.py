"""`rap render`: videos of single episodes, headless, at tiny sizes; one-line errors that write nothing."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from eval_helpers import make_run_dir
from rap.cli.main import cli
from rap.envs import parse_setting
from rap.eval import SuiteCase, evaluate_cases, load_run
from rap.util import gl
from rap.util.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "results" / "hopper-small" / "runs" / "hopper"
RAP3 = RUNS / "rap3" / "seed0"  # committed: a trained agent with 3 adversaries
PPO = RUNS / "ppo" / "seed0"
EVERY = 5  # Hopper: dt 8 ms, every 5th step drawn (25 fps, real time)

can_render = gl.has_display() or os.environ.get("MUJOCO_GL") or gl.choose_gl_backend({}) is not None
needs_gl = pytest.mark.skipif(not can_render, reason="no display and neither EGL nor OSMesa installed")


def invoke(*args):
    return CliRunner().invoke(cli, ["render", *map(str, args)])


def expected_frames(lengths, every=EVERY):
    """The initial frame, every `every`-th step, and the step where an episode ended (if not on that grid)."""
    last = max(lengths)
    return 1 + len({t for t in range(1, last + 1) if t % every == 0 or t in lengths})


def gif_facts(path):
    with Image.open(path) as image:
        return image.n_frames, image.size, image.info["duration"]


def panel_lines(stdout):
    """{label: (steps, return)} from the summary lines `  LABEL: N steps, return R (how)`."""
    facts = {}
    for line in stdout.splitlines()[1:]:
        label, _, rest = line.strip().rpartition(": ")
        steps, _, rest = rest.partition(" steps, return ")
        facts[label] = (int(steps), float(rest.split()[0]))
    return facts


@needs_gl
def test_gif_of_one_episode_through_the_command_in_a_fresh_process(tmp_path):
    """A subprocess with no MUJOCO_GL: the command picks a headless backend itself."""
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = tmp_path / "hopper.gif"
    result = subprocess.run([sys.executable, "-m", "rap.cli.main", "render", str(RAP3), "--steps", "40",
                             "--width", "64", "--height", "48", "--out", str(out)],
                            capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert result.returncode == 0, result.stderr
    assert gif_facts(out) == (expected_frames([40]), (64, 48), 40)
    assert result.stdout.startswith(f"render (sampled actions): {expected_frames([40])} frames of 64x48 at 25 fps")
    assert panel_lines(result.stdout)["rap3/seed0"][0] == 40
    assert sorted(os.listdir(tmp_path)) == ["hopper.gif"]  # no temporary left, no MUJOCO_LOG.TXT


@needs_gl
def test_side_by_side_doubles_the_width_and_shows_the_episodes_evaluation_runs(tmp_path):
    run = make_run_dir(tmp_path, agent_constant=1.0)  # falls within 30 steps, a little sooner on holdout B
    out = tmp_path / "compare.gif"
    result = invoke(run, "--compare-setting", "B", "--adversary", 1, "--width", 48, "--height", 32, "--out", out)
    assert result.exit_code == 0, result.output
    facts = panel_lines(result.stdout)
    assert list(facts) == ["nominal  adversary 1", "B  adversary 1"]
    lengths = [steps for steps, _ in facts.values()]
    assert lengths[0] != lengths[1] and "(fell)" in result.stdout
    frames, size, _ = gif_facts(out)
    assert size == (96, 32) and frames == expected_frames(lengths)
    # the same episodes as `rap eval --episodes 1 --seed 0` runs: the same lengths and returns
    target = load_run(run)
    adversary = target.adversaries[1]
    cases = [SuiteCase(parse_setting("nominal", "hopper"), adversary), SuiteCase(parse_setting("B", "hopper"),
                                                                                 adversary)]
    table = evaluate_cases(target, cases, 1, seed=0, progress=False)
    assert [steps for steps, _ in facts.values()] == table["length"].tolist()
    assert [episode_return for _, episode_return in facts.values()] == pytest.approx(table["return"], abs=0.05)


@needs_gl
def test_compare_run_puts_two_agents_side_by_side(tmp_path):
    out = tmp_path / "ppo-vs-rap.gif"
    result = invoke(PPO, "--compare-run", RAP3, "--setting", "friction=0.8,torso_mass=1.2", "--steps", 20,
                    "--width", 40, "--height", 30, "--out", out)
    assert result.exit_code == 0, result.output
    assert list(panel_lines(result.stdout)) == ["ppo/seed0  friction=0.8,torso_mass=1.2",
                                                "rap3/seed0  friction=0.8,torso_mass=1.2"]
    assert gif_facts(out)[:2] == (expected_frames([20]), (80, 30))


def png_rows(path, height):
    """A .png still's rows, each an [height, width, 3] array."""
    with Image.open(path) as image:
        pixels = np.asarray(image.convert("RGB"))
    assert pixels.shape[0] % height == 0
    return [pixels[top:top + height] for top in range(0, pixels.shape[0], height)]


@needs_gl
def test_a_png_still_holds_the_videos_frames_at_evenly_spaced_steps(tmp_path):
    still, video = tmp_path / "hopper.png", tmp_path / "hopper.gif"
    common = [RAP3, "--steps", 40, "--width", 48, "--height", 32, "--seed", 1]
    result = invoke(*common, "--stills", 5, "--out", still)
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("render (sampled actions): a still of 5 rows of 48x32, at agent steps "
                                    "0, 10, 20, 30, 40 -> ")
    assert invoke(*common, "--out", video).exit_code == 0
    rows = png_rows(still, 32)
    with Image.open(video) as gif:
        frames = []
        for index in range(gif.n_frames):
            gif.seek(index)
            frames.append(np.asarray(gif.convert("RGB"), dtype=float))
    # each row is the video's frame of its step (every 5th step is drawn), up to the GIF's 256-colour palette,
    # and nearer it than to any other frame
    for row, step in zip(rows, (0, 10, 20, 30, 40)):
        distances = [np.abs(row - frame).mean() for frame in frames]
        assert int(np.argmin(distances)) == step // EVERY and distances[step // EVERY] < 3.0


@needs_gl
def test_a_still_ends_where_the_episode_ends_and_draws_no_step_twice(tmp_path):
    run = make_run_dir(tmp_path, agent_constant=1.0)  # falls within 30 steps
    result = invoke(run, "--stills", 4, "--width", 32, "--height", 24, "--out", tmp_path / "fall.png")
    assert result.exit_code == 0, result.output
    fell_at = panel_lines(result.stdout.replace("a still of", ""))
    (steps, _), = fell_at.values()
    assert "(fell)" in result.stdout and f"at agent steps 0, {steps} -> " in result.stdout
    assert len(png_rows(tmp_path / "fall.png", 24)) == 2
    # Hopper draws every 5th step: moments 0, 4, 8, 12 are drawn at 0, 5, 10 and the last step, 12; ten
    # moments over 3 steps (0, 0, 1, 1, 1, 2, 2, 2, 3, 3) are drawn once each at 0 and 3
    result = invoke(RAP3, "--steps", 12, "--stills", 4, "--width", 32, "--height", 24, "--out", tmp_path / "a.png")
    assert "at agent steps 0, 5, 10, 12 -> " in result.stdout and len(png_rows(tmp_path / "a.png", 24)) == 4
    result = invoke(RAP3, "--steps", 3, "--stills", 10, "--width", 32, "--height", 24, "--out", tmp_path / "b.png")
    assert "at agent steps 0, 3 -> " in result.stdout and len(png_rows(tmp_path / "b.png", 24)) == 2


@needs_gl
def test_the_floor_is_drawn_under_a_robot_that_has_run_past_its_edge():
    from rap.envs.robots import get_robot
    from rap.eval.render import _FrameRenderer

    renderer = _FrameRenderer(get_robot("hopper"), 64, 48)  # Hopper's floor is drawn 40 m across
    try:
        def at(x):
            qpos = renderer.model.qpos0.copy()
            qpos[0] = x
            return renderer.draw(qpos, np.zeros(renderer.model.nv)).astype(float)

        home, far, moved = at(0.0), at(300.0), at(0.3)  # 300 m: 450 whole tiles of the checker (40 m / 60)
    finally:
        renderer.close()
    ground = slice(32, None)  # the frame's lower third: the floor in front of the camera
    assert np.abs(far[ground] - home[ground]).mean() < 3.0  # the same checker under it, not the void
    assert np.abs(moved[ground] - home[ground]).mean() > 10.0  # and the checker stays on the ground as it runs


@pytest.mark.parametrize("stills,message", [(1, "--stills must be a number of rows from 2 to 100"),
                                            (101, "--stills must be a number of rows from 2 to 100")])
def test_a_still_of_too_few_or_too_many_rows_is_refused(tmp_path, stills, message):
    result = invoke(RAP3, "--stills", stills, "--out", tmp_path / "still.png")
    assert result.exit_code == 2 and message in result.stderr and os.listdir(tmp_path) == []


@needs_gl
def test_mp4_when_its_writer_is_installed(tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "hopper.mp4"
    result = invoke("--policy", RAP3 / "agent.onnx", "--env", "hopper", "--steps", 10, "--width", 32, "--height", 32,
                    "--out", out)
    assert result.exit_code == 0, result.output
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    assert tuple(meta["size"]) == (32, 32) and sum(1 for _ in reader) == expected_frames([10])


@pytest.mark.parametrize("args,message", [
    (["--policy", RAP3 / "agent.onnx", "--env", "walker"], "Invalid value for '--env': 'walker' is neither a robot"),
    ([RUNS / "no-such-run"], "does not exist"),
    ([RAP3, "--adversary", 3], "--adversary 3 is out of range"),
    ([RAP3, "--adversary", -1], "--adversary -1 is out of range"),
    (["--policy", RAP3 / "agent.onnx", "--env", "hopper", "--adversary", 0], "a lone --policy has no adversaries"),
    ([RAP3, "--setting", "friction=abc"], "is not a number"),
    ([RAP3, "--setting", "gravity=2"], "does not parse"),
    ([RAP3, "--compare-setting", "A", "--compare-run", PPO], "not both"),
    ([RAP3, "--steps", 0], "--steps must be a positive number"),
    ([RAP3, "--width", 8], "the width must be"),
    ([RAP3, "--policy", RAP3 / "agent.onnx"], "not both and not neither"),
    ([RAP3, "--stills", 3], "--stills is the number of rows of a .png still"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, args, message):
    result = invoke(*args, "--out", tmp_path / "video.gif")
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1 and lines[0].startswith("rap: error: "), result.output
    assert message in lines[0]
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("name", ["video.avi", "video", "folder"])
def test_an_output_that_is_not_a_gif_or_mp4_file_is_refused(tmp_path, name):
    (tmp_path / "folder.gif").mkdir()
    out = tmp_path / ("folder.gif" if name == "folder" else name)
    result = invoke(RAP3, "--out", out)
    assert result.exit_code == 2 and result.stderr.startswith("rap: error: --out"), result.output
    assert sorted(os.listdir(tmp_path)) == ["folder.gif"] and not os.listdir(tmp_path / "folder.gif")


def test_a_run_without_adversaries_says_so(tmp_path):
    run = make_run_dir(tmp_path, adversary_constants=())
    result = invoke(run, "--adversary", 0, "--out", tmp_path / "video.gif")
    assert result.exit_code == 2 and "has no adversaries" in result.stderr
    assert not (tmp_path / "video.gif").exists()


def test_mp4_without_its_writer_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails as if not installed
    result = invoke(RAP3, "--out", tmp_path / "video.mp4")
    assert result.exit_code == 2 and "pip install 'rap-rl[video]'" in result.stderr and ".gif" in result.stderr
    assert os.listdir(tmp_path) == []


def test_no_opengl_is_one_line_naming_what_to_install(tmp_path, monkeypatch):
    import rap.eval.render as render

    def no_context(*args, **kwargs):
        raise RuntimeError("gladLoadGL error\nmore detail")

    monkeypatch.setattr(render.mujoco, "Renderer", no_context)
    result = invoke(RAP3, "--steps", 5, "--out", tmp_path / "video.gif")
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1, result.output
    assert "gladLoadGL error" in lines[0] and "apt install libegl1" in lines[0] and "libosmesa6" in lines[0]
    assert os.listdir(tmp_path) == []


def test_gl_backend_choice(monkeypatch):
    found = {"EGL": None, "OSMesa": None}
    monkeypatch.setattr(gl.ctypes.util, "find_library", lambda name: found[name])
    monkeypatch.setattr(gl.sys, "platform", "linux")
    environ = {"MUJOCO_GL": "glfw"}
    assert gl.choose_gl_backend(environ) == "glfw" and environ == {"MUJOCO_GL": "glfw"}  # the user's choice
    environ = {"DISPLAY": ":0"}
    assert gl.choose_gl_backend(environ) is None and "MUJOCO_GL" not in environ  # a display: GLFW works
    environ = {}
    assert gl.choose_gl_backend(environ) is None and environ == {}
    with pytest.raises(UserError, match="apt install libegl1"):
        gl.choose_gl_backend({}, strict=True)
    found["OSMesa"] = "libOSMesa.so.8"
    assert gl.choose_gl_backend(environ) == "osmesa" and environ == {"MUJOCO_GL": "osmesa"}
    found["EGL"] = "libEGL.so.1"
    environ = {}
    assert gl.choose_gl_backend(environ) == "egl" and environ == {"MUJOCO_GL": "egl"}
