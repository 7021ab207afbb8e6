"""Videos of single episodes (`rap render`): the agent on its robot, headless, optionally under a dynamics
setting and with one of its run's adversaries acting; or two episodes side by side (the same agent nominal and
under a setting, or two runs' agents, PPO next to RAP), each panel labelled.

The frames are of exactly the simulated episode. It runs in the simulator evaluation uses (a `RobotBatch` of
one env: the same rewards, termination, clipped adversary action and previous-action observation), and after
each step its state (qpos, qvel) is copied into a rendering `MjData` of the robot's model, which
`mujoco.Renderer` draws from the model's tracking camera. Seed S starts from the initial state of the episode
`rap eval --episodes 1 --seed S` runs, with the same action noise (sampled actions, the default of both, or
`--deterministic` in both), so the return a video shows is the one evaluation reports.

Every k-th step is drawn, k chosen so that the video plays in real time at no more than `MAX_FPS` frames per
second (Hopper: every 5th step, 25 fps; HalfCheetah and Ant: every step, 20 fps); the last state is always
drawn. GIF needs only Pillow; MP4 needs imageio-ffmpeg (`pip install 'rap-rl[video]'`).

A `.png` is a still for a page or a paper rather than a video: `stills` moments of the episode, one row each,
top to bottom, at the drawn steps nearest `stills` evenly spaced steps of `steps` (step 0 first), and the last
state drawn as the last row, so an episode that ends early ends its still there.

OpenGL: without a display `rap render` selects EGL or OSMesa before MuJoCo loads (`rap.util.gl`). From
Python, call `rap.util.gl.choose_gl_backend()` (or set `MUJOCO_GL=egl`) before anything imports mujoco:

    from rap.util.gl import choose_gl_backend
    choose_gl_backend()
    from rap.envs import parse_setting
    from rap.eval import load_run
    from rap.eval.render import RenderPanel, render_video
    target = load_run("runs/hopper-rap3")
    render_video([RenderPanel(target, label="nominal"),
                  RenderPanel(target, parse_setting("friction=0.8", "hopper"), label="friction 0.8")],
                 "hopper.gif", steps=300)
"""

from __future__ import annotations

import copy
import math
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from rap.envs.dynamics import NOMINAL, DynamicsSetting, parse_setting
from rap.envs.robots import HOLDOUT_NAMES, RobotSpec, nominal_model
from rap.eval.policy import ActionSource, require_sampling
from rap.eval.suites import friction_range_of
from rap.sim.episodes import action_noise_streams, episode_seeds, initial_states
from rap.eval.targets import EvalTarget, load_run, target_from_onnx
from rap.sim.batched import ROOT_BODY, RobotBatch
from rap.util.errors import UserError
from rap.util.files import atomic_write
from rap.util.gl import GL_INSTALL_HINT
from rap.util.text import action_mode, counted

__all__ = ["DEFAULT_STILLS", "MAX_FPS", "OUTPUT_FORMATS", "VIDEO_FORMATS", "PanelResult", "RenderPanel",
           "RenderResult", "frame_every", "outside_the_suites", "render_command", "render_video", "still_moments"]

VIDEO_FORMATS = (".gif", ".mp4")
STILL_FORMAT = ".png"
OUTPUT_FORMATS = (*VIDEO_FORMATS, STILL_FORMAT)
DEFAULT_STILLS = 6  # a .png's rows: enough to show a gait's course over an episode, few enough for a page
MAX_FPS = 50.0
MP4_INSTALL = "pip install 'rap-rl[video]'"
MAX_SIZE = 4096


@dataclass(frozen=True)
class RenderPanel:
    """One episode of a video: `target`'s agent on `setting`, with `adversary` acting every step (None: none)."""

    target: EvalTarget
    setting: DynamicsSetting = NOMINAL
    adversary: ActionSource | None = None
    label: str = ""


@dataclass(frozen=True)
class PanelResult:
    """How a panel's episode went: steps run, its return, and whether it ended (`terminated`: it fell;
    `truncated`: the time limit). Neither means `steps` stopped it first."""

    label: str
    steps: int
    episode_return: float
    terminated: bool
    truncated: bool


@dataclass(frozen=True)
class RenderResult:
    """The video written: its path, frame count, frame size (the panels side by side), rate and steps per frame.
    For a .png still, `frames` counts its rows and `moments` names each row's agent step (empty for a video)."""

    path: str
    frames: int
    width: int
    height: int
    fps: float
    steps_per_frame: int
    panels: tuple[PanelResult, ...]
    moments: tuple[int, ...] = ()


def frame_every(dt: float) -> int:
    """Agent steps per frame for an agent step of `dt` seconds: the fewest that keep the video at or below
    `MAX_FPS` in real time, taking a few more where that makes a frame a whole number of GIF ticks (10 ms).

    >>> frame_every(0.008), frame_every(0.05)
    (5, 1)
    """
    fewest = max(1, math.ceil(1.0 / (dt * MAX_FPS) - 1e-9))
    for k in range(fewest, fewest + 10):
        ticks = k * dt * 100
        if abs(ticks - round(ticks)) < 1e-6:
            return k
    return fewest


# ------------------------------------------------------------------------------------------------ output
def check_video_path(path: str | os.PathLike) -> str:
    """The format (`.gif`/`.mp4`/`.png`) of an output path; UserError for another extension, a folder, or an .mp4
    without its writer installed."""
    path = os.fspath(path)
    extension = os.path.splitext(path)[1].lower()
    if extension not in OUTPUT_FORMATS:
        raise UserError(f"--out {path}: the video must be a .gif or an .mp4 file, or a .png still (got "
                        f"{extension or 'no extension'})")
    if os.path.isdir(path):
        raise UserError(f"--out {path} is a folder; give a file name ending in .gif, .mp4 or .png")
    if extension == ".mp4":
        _mp4_library()
    return extension


def _mp4_library():
    try:
        import imageio_ffmpeg  # the ffmpeg binary and its pipe, as imageio's FFMPEG plugin uses them
    except ImportError:
        raise UserError(f"writing .mp4 needs imageio-ffmpeg: {MP4_INSTALL}, or write a .gif (Pillow, always "
                        "installed)") from None
    return imageio_ffmpeg


def still_moments(stills: int, steps: int) -> list[int]:
    """The agent steps a .png's `stills` rows aim at: evenly spaced from 0 to `steps`, each a whole step.

    >>> still_moments(5, 1000), still_moments(3, 10)
    ([0, 250, 500, 750, 1000], [0, 5, 10])
    """
    return [round(row * steps / (stills - 1)) for row in range(stills)]


class _StillWriter:
    """A .png of the first drawn frame at or after each moment, one row each, and the last frame drawn as the
    last row (where the episode ended before the last moment). Holds only the rows, not the episode."""

    def __init__(self, path: str, moments: Sequence[int]):
        self.path, self.moments = path, list(moments)
        self.rows: list[tuple[int, np.ndarray]] = []
        self.last: tuple[int, np.ndarray] | None = None
        self._next = 0  # index of the first moment not yet drawn

    def add(self, frame: np.ndarray, step: int) -> None:
        self.last = (step, frame)
        if self._next < len(self.moments) and step >= self.moments[self._next]:
            self.rows.append((step, frame))
            while self._next < len(self.moments) and self.moments[self._next] <= step:
                self._next += 1  # a frame drawn after two moments stands for both: no row twice

    def close(self) -> None:
        if self.last is not None and (not self.rows or self.rows[-1][0] != self.last[0]):
            self.rows.append(self.last)
        Image.fromarray(np.concatenate([frame for _, frame in self.rows], axis=0)).save(self.path, format="PNG",
                                                                                       optimize=True)

    @property
    def steps(self) -> tuple[int, ...]:
        return tuple(step for step, _ in self.rows)


class _GifWriter:
    def __init__(self, path: str, fps: float):
        self.path = path
        self.duration_ms = round(1000.0 / fps)
        self.frames: list[Image.Image] = []

    def add(self, frame: np.ndarray, step: int) -> None:
        # kept as 256-colour images (a third of RGB's memory); Pillow writes each with its own palette
        self.frames.append(Image.fromarray(frame).quantize(256, method=Image.Quantize.FASTOCTREE))

    def close(self) -> None:
        self.frames[0].save(self.path, format="GIF", save_all=True, append_images=self.frames[1:],
                            duration=self.duration_ms, loop=0)


class _Mp4Writer:
    def __init__(self, path: str, fps: float):
        self._path, self._fps = path, fps
        self._writer = None

    def add(self, frame: np.ndarray, step: int) -> None:
        if self._writer is None:
            # the temporary file's name does not end in .mp4, so the container is named; H.264 in yuv420p plays
            # everywhere and needs even sizes, which render_video checks (macro_block_size=1: never resize)
            height, width = frame.shape[:2]
            self._writer = _mp4_library().write_frames(
                self._path, (width, height), fps=self._fps, codec="libx264", pix_fmt_in="rgb24",
                pix_fmt_out="yuv420p", macro_block_size=1, ffmpeg_log_level="error", output_params=["-f", "mp4"])
            self._writer.send(None)
        self._writer.send(np.ascontiguousarray(frame))

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


# ---------------------------------------------------------------------------------------------- drawing
class _FrameRenderer:
    """Draws a robot's state with `mujoco.Renderer` from the model's `track` camera (the free camera if none)."""

    def __init__(self, robot, width: int, height: int):
        model = copy.copy(nominal_model(robot.name))
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        # a shadow map twice the frame's size looks the same as the model's 4096 and, rendered in software
        # (Mesa's EGL or OSMesa on a machine without a GPU), costs a fraction of the time
        shadow = 256
        while shadow < 2 * max(width, height):
            shadow *= 2
        model.vis.quality.shadowsize = min(model.vis.quality.shadowsize, shadow)
        self.model, self.data = model, mujoco.MjData(model)
        self.floors = _floor_tiles(model)
        try:
            self.renderer = mujoco.Renderer(model, height, width)
        except Exception as error:  # each GL backend fails in its own way (ImportError, FatalError, GLError, ...)
            detail = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            backend = os.environ.get("MUJOCO_GL") or "the default (GLFW, needs a display)"
            raise UserError(f"MuJoCo cannot render with MUJOCO_GL={backend} ({detail}); {GL_INSTALL_HINT}") \
                from None
        self.camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "track")

    def draw(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """`[height, width, 3]` uint8 of the state (qpos `[nq]`, qvel `[nv]`)."""
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)
        root = self.data.xpos[ROOT_BODY, :2]
        for geom, origin, tile in self.floors:  # the drawn floors under the robot (mj_forward leaves the world's)
            self.data.geom_xpos[geom, :2] = origin + np.round((root - origin) / tile) * tile
        self.renderer.update_scene(self.data, camera=self.camera)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


def _floor_tiles(model: mujoco.MjModel) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(geom, its x-y position, its texture's tile in metres `[2]`) for each textured plane of the world body.

    A plane collides everywhere but is drawn only over its size (40 m across for Hopper, 80 m for HalfCheetah
    and Ant), and a fast agent leaves that behind within seconds (HalfCheetah at 5,000 runs 5 m a second), after
    which it runs in the void and its motion cannot be seen. The rendering data (never the simulated robot's)
    moves each such plane under the robot by whole tiles of its texture, so the pattern stays where it is on
    the ground (an untextured plane, by whole widths). The tile is the plane's width over its material's
    texrepeat, or 1 / texrepeat with texuniform (MuJoCo's XML reference, `material/texrepeat`). A plane of size
    0 is drawn without end already and is left alone."""
    floors = []
    for geom in np.flatnonzero((model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE) & (model.geom_bodyid == 0)):
        material, width = model.geom_matid[geom], 2.0 * model.geom_size[geom, :2].astype(np.float64)
        if not (width > 0).all():
            continue
        repeat = model.mat_texrepeat[material].astype(np.float64) if material >= 0 else np.zeros(2)
        textured = material >= 0 and (np.asarray(model.mat_texid[material]) >= 0).any() and (repeat > 0).all()
        if not textured:
            tile = width
        else:
            tile = 1.0 / repeat if model.mat_texuniform[material] else width / repeat
        floors.append((int(geom), model.geom_pos[geom, :2].copy(), tile))
    return floors


def _caption(image: np.ndarray, text: str, font) -> np.ndarray:
    picture = Image.fromarray(image)
    ImageDraw.Draw(picture).multiline_text((6, 4), text, fill=(255, 255, 255), font=font, stroke_width=2,
                                           stroke_fill=(0, 0, 0))
    return np.asarray(picture)


# ---------------------------------------------------------------------------------------------- episodes
class _Episode:
    """One panel's episode, stepped exactly as `evaluate_cases` steps an env (agent, then adversary, acting)."""

    def __init__(self, panel: RenderPanel, seed: int, stochastic: bool):
        self.panel = panel
        target = panel.target
        initial_seed, action_seed, _ = episode_seeds(seed)
        self.sim = RobotBatch(target.robot, 1, dynamics=[panel.setting], adversary_strength=target.adversary_strength,
                              observe_previous_action=target.observe_previous_action, num_threads=1,
                              seed=initial_seed, autoreset=False)
        self.sim.reset()
        self.sim.set_state(*initial_states(target.robot, 1, initial_seed))
        self.obs = self.sim.observe()
        self.stochastic = stochastic
        self.agent_noise, self.adversary_noise = action_noise_streams(action_seed)  # as evaluate_cases draws
        self.steps, self.episode_return = 0, 0.0
        self.terminated = self.truncated = False
        self.image: np.ndarray | None = None
        self.drawn_at = -1

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated

    def step(self) -> None:
        agent = self.panel.target.agent
        agent_action = agent.act(self.obs, self.agent_noise.standard_normal((1, agent.action_dim))
                                 if self.stochastic else None)
        adversary = self.panel.adversary
        adversary_action = None if adversary is None else adversary.act(
            self.obs, self.adversary_noise.standard_normal((1, adversary.action_dim)) if self.stochastic else None)
        result = self.sim.step(agent_action, adversary_action, active=np.ones(1, dtype=bool))
        self.steps += 1
        self.episode_return += float(result.reward[0])
        self.obs = result.obs
        if result.done[0]:
            self.episode_return = float(result.episode_return[0])
            self.terminated, self.truncated = bool(result.terminated[0]), bool(result.truncated[0])

    def frame(self, renderer: _FrameRenderer) -> np.ndarray:
        if self.drawn_at != self.steps:  # an ended episode keeps showing its last state
            physics = self.sim.physics
            self.image = renderer.draw(physics.qpos[0], physics.qvel[0])
            self.drawn_at = self.steps
        return self.image

    def caption(self) -> str:
        """Two lines: the panel's label, then time, return so far and how the episode ended."""
        ended = "  fell" if self.terminated else "  time limit" if self.truncated else ""
        return (f"{self.panel.label}\n"
                f"{self.steps * self.sim.dt:.2f} s  return {self.episode_return:.0f}{ended}")

    def result(self) -> PanelResult:
        return PanelResult(self.panel.label, self.steps, self.episode_return, self.terminated, self.truncated)

    def close(self) -> None:
        self.sim.close()


def _check_size(what: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 16 <= value <= MAX_SIZE:
        raise UserError(f"{what} must be a whole number of pixels from 16 to {MAX_SIZE}, got {value!r}")
    return int(value)


def render_video(panels: Sequence[RenderPanel], out: str | os.PathLike, *, seed: int = 0, steps: int | None = None,
                 width: int = 480, height: int = 360, stochastic: bool = True,
                 caption: bool = True, stills: int | None = None) -> RenderResult:
    """Record one episode per panel (at most `steps` agent steps; default the time limit) and write them side by
    side, `width` x `height` pixels each, to `out` (.gif or .mp4; a .png still of `stills` moments, default
    DEFAULT_STILLS, stacked top to bottom), atomically: nothing is written on failure.

    Everything is checked before the first step: the format, sizes, one robot for all panels, sampling outputs
    with `stochastic`, and that MuJoCo can render here.
    """
    out = os.fspath(out)
    extension = check_video_path(out)
    if not panels:
        raise UserError("a video needs at least one panel (an agent to show)")
    width, height = _check_size("the width", width), _check_size("the height", height)
    if extension == ".mp4" and (width % 2 or height % 2):
        raise UserError(f"an .mp4 (H.264) needs an even width and height, got {width}x{height}")
    if stills is not None and extension != STILL_FORMAT:
        raise UserError(f"--stills is the number of rows of a .png still; --out {out} is a video (give --out "
                        "FILE.png, or leave --stills out)")
    stills = DEFAULT_STILLS if stills is None else stills
    if isinstance(stills, bool) or not isinstance(stills, (int, np.integer)) or not 2 <= stills <= 100:
        raise UserError(f"--stills must be a number of rows from 2 to 100 (the first state and the last at "
                        f"least), got {stills!r}")
    robot = panels[0].target.robot
    if robot.generic:
        raise UserError(f"rap render draws the described robots; {robot.name} comes from a robot file (render it "
                        "with its own Gymnasium env's render_mode)")
    for panel in panels:
        if panel.target.robot.name != robot.name:
            raise UserError(f"the panels show different robots ({robot.name} and {panel.target.robot.name}); "
                            "a side-by-side video compares agents of one robot")
        if stochastic:
            require_sampling(panel.target.agent)
            if panel.adversary is not None:
                require_sampling(panel.adversary)
    max_steps = robot.max_episode_steps if steps is None else steps
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise UserError(f"--steps must be a positive number of agent steps, got {steps!r}")
    dt = nominal_model(robot.name).opt.timestep * robot.frame_skip
    every = frame_every(dt)
    fps = 1.0 / (dt * every)
    font = ImageFont.load_default(size=max(10, height // 22)) if caption else None

    renderer = _FrameRenderer(robot, width, height)  # fails here, before any episode or file, if GL cannot draw
    episodes: list[_Episode] = []
    frames = 0
    try:
        episodes = [_Episode(panel, seed, stochastic) for panel in panels]

        def emit(writer, step: int) -> None:
            nonlocal frames
            images = [episode.frame(renderer) for episode in episodes]
            if caption:
                images = [_caption(image, episode.caption(), font) for image, episode in zip(images, episodes)]
            writer.add(np.concatenate(images, axis=1) if len(images) > 1 else images[0], step)
            frames += 1

        def write(tmp: str) -> None:
            nonlocal writer
            writer = (_StillWriter(tmp, still_moments(stills, max_steps)) if extension == STILL_FORMAT else
                      (_GifWriter if extension == ".gif" else _Mp4Writer)(tmp, fps))
            emit(writer, 0)
            t = 0
            while t < max_steps and not all(episode.done for episode in episodes):
                t += 1
                ended = False
                for episode in episodes:
                    if not episode.done:
                        episode.step()
                        ended |= episode.done
                if t % every == 0 or ended or t == max_steps:
                    emit(writer, t)
            writer.close()

        writer = None
        atomic_write(out, write)
    finally:
        for episode in episodes:
            episode.close()
        renderer.close()
    moments = writer.steps if isinstance(writer, _StillWriter) else ()
    return RenderResult(out, len(moments) if moments else frames, width * len(panels), height, fps, every,
                        tuple(episode.result() for episode in episodes), moments)


# ---------------------------------------------------------------------------------------------- command
def _run_label(target: EvalTarget) -> str:
    """A run's label for a panel: the last two parts of its path (`ppo/seed0`), or a policy file's stem."""
    if target.source.endswith(".onnx"):
        return target.label
    parts = os.path.normpath(target.source).split(os.sep)
    return "/".join(parts[-2:]) if len(parts) >= 2 and parts[-2] not in ("", ".") else parts[-1]


def _pick_adversary(target: EvalTarget, index: int | None, from_policy: bool) -> ActionSource | None:
    if index is None:
        return None
    if from_policy:
        raise UserError("--adversary K acts with RUN_DIR/adversary_K.onnx; a lone --policy has no adversaries "
                        "(give a run directory instead)")
    count = len(target.adversaries)
    if count == 0:
        raise UserError(f"run {target.source} has no adversaries (policy.json lists none); leave out --adversary")
    if isinstance(index, bool) or not 0 <= index < count:
        raise UserError(f"--adversary {index} is out of range: run {target.source} has "
                        f"{counted(count, 'adversary', 'adversaries')}, "
                        f"0 to {count - 1} (adversary_<k>.onnx)")
    return target.adversaries[index]


def outside_the_suites(text: str, setting: DynamicsSetting, robot: RobotSpec,
                       friction_range: str | None = None) -> list[str]:
    """What in a `--setting` lies outside the dynamics the suites evaluate (REFERENCE 3): a scale beyond the
    validation grid's range (which the holdouts' extremes also lie in) that is not the nominal 1. Such a setting
    is allowed, since a video may show anything, but said, since its return compares with nothing in eval/."""
    if str(text).strip() in ("nominal", *HOLDOUT_NAMES):  # the nominal suite's and the holdout suite's own
        return []
    masses = dict(setting.body_mass_scales)
    scales = (("friction scale", setting.friction_scale, friction_range_of(robot, friction_range)),
              (f"{robot.torso_body} mass scale", masses.get(robot.torso_body, 1.0), robot.mass_range))
    return [f"--setting {text}: its {what} {value:g} lies outside what {robot.name}'s suites evaluate, "
            f"{low:g}-{high:g} (the validation grid and holdouts, REFERENCE 3) and 1 (nominal); the video shows it "
            "all the same"
            for what, value, (low, high) in scales
            if not (low - 1e-9 <= value <= high + 1e-9 or math.isclose(value, 1.0))]


def render_command(run_dir: str | None, *, out: str, policy: str | None = None, robot: str | None = None,
                   setting: str | None = None, adversary: int | None = None, seed: int = 0,
                   steps: int | None = None, compare_setting: str | None = None, compare_run: str | None = None,
                   friction_range: str | None = None, width: int = 480, height: int = 360,
                   stochastic: bool = True, caption: bool = True, stills: int | None = None,
                   warn: Callable[[str], None] | None = None) -> list[str]:
    """`rap render`: check everything, record, write `out`; returns the lines to print. A setting outside the
    suites' dynamics (`outside_the_suites`) is said once through `warn` (default: a Python UserWarning) before
    the episode runs."""
    if (run_dir is None) == (policy is None):
        raise UserError("give a run directory (rap render DIR --out FILE.gif) or a policy file (rap render "
                        "--policy FILE.onnx --env ROBOT --out FILE.gif), not both and not neither")
    if policy is not None and robot is None:
        raise UserError("--policy needs --env ROBOT, the robot it acts on")
    if policy is None and robot is not None:
        raise UserError("--env is for --policy only; a run directory names its robot in policy.json")
    if compare_setting is not None and compare_run is not None:
        raise UserError("give --compare-setting or --compare-run, not both: a video has two panels")
    check_video_path(out)
    target = target_from_onnx(policy, robot) if policy is not None else load_run(run_dir)
    friction_range_of(target.robot, friction_range)  # a range the robot lacks, whatever the setting
    main_setting = parse_setting(setting, target.robot, friction_range) if setting else NOMINAL
    acting = _pick_adversary(target, adversary, from_policy=policy is not None)
    suffix = f"  adversary {adversary}" if acting is not None else ""
    conditions = (f"  {setting}" if setting else "") + suffix  # what both panels of --compare-run share
    if compare_setting is not None:
        other_setting = parse_setting(compare_setting, target.robot, friction_range)
        panels = [RenderPanel(target, main_setting, acting, (setting or "nominal") + suffix),
                  RenderPanel(target, other_setting, acting, compare_setting + suffix)]
    elif compare_run is not None:
        other = load_run(compare_run)
        if other.robot.name != target.robot.name:
            raise UserError(f"--compare-run {compare_run} is a {other.robot.name} run, but the video shows "
                            f"{target.robot.name}; compare runs of one robot")
        if acting is not None and acting.obs_dim != other.agent.obs_dim:
            raise UserError(f"adversary {adversary} sees observations of size {acting.obs_dim}, but "
                            f"{compare_run}'s agent takes {other.agent.obs_dim}; compare runs that observe alike")
        panels = [RenderPanel(target, main_setting, acting, _run_label(target) + conditions),
                  RenderPanel(other, main_setting, acting, _run_label(other) + conditions)]
    else:
        panels = [RenderPanel(target, main_setting, acting, _run_label(target) + conditions)]
    notes = outside_the_suites(setting, main_setting, target.robot, friction_range) if setting else []
    if compare_setting is not None:
        notes += outside_the_suites(compare_setting, other_setting, target.robot, friction_range)
    for note in notes:
        if warn is not None:
            warn(note)
        else:
            warnings.warn(note, UserWarning, stacklevel=2)
    result = render_video(panels, out, seed=seed, steps=steps, width=width, height=height, stochastic=stochastic,
                          caption=caption, stills=stills)
    every = "every agent step" if result.steps_per_frame == 1 else f"every {result.steps_per_frame} agent steps"
    if result.moments:
        lines = [f"render ({action_mode(stochastic)}): a still of {counted(result.frames, 'row')} of "
                 f"{result.width}x{result.height}, at agent steps {', '.join(map(str, result.moments))} "
                 f"-> {result.path}"]
    else:
        lines = [f"render ({action_mode(stochastic)}): {counted(result.frames, 'frame')} of "
                 f"{result.width}x{result.height} at {result.fps:g} fps ({every}) -> {result.path}"]
    for panel in result.panels:
        how = "fell" if panel.terminated else "time limit" if panel.truncated else "stopped by --steps"
        lines.append(f"  {panel.label}: {counted(panel.steps, 'step')}, return {panel.episode_return:.1f} ({how})")
    return lines
