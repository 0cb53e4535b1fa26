"""LeRobot env config ``blindfold_peg`` (``--env.type=blindfold_peg``): MuJoCo peg insertion with a Panda.

``create_envs`` returns two suites, ``train_shapes`` and ``unseen_shapes``, each one vector env whose episodes
play that suite's shapes in turn: under ``lerobot-eval --seed=S`` episode k has reset seed S + k and plays
shape ``shapes[(S + k) % len(shapes)]``, so every shape gets the same number of attempts (the paper: 24 per
shape) and the same seed gives the same episodes. The two shape sets must not overlap.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import gymnasium as gym
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE
from lerobot.envs.utils import FreezeAfterEpisodeEnd

from lerobot_blindfold.blindfolds.config import HoleMaskConfig
from lerobot_blindfold.peg import GAME
from lerobot_blindfold.peg.shapes import BOARD_OUTLINES, SHAPES, TRAIN_SHAPES

from .facts import SUCCESS_SCORE, GameFacts

CAMERAS = ("wrist_1", "wrist_2")
STATE_DIM = 19  # lerobot_blindfold.peg.env.STATE_DIM (not imported: that module pulls in MuJoCo)
GYM_ID = "lerobot_blindfold/PegInsertion-v0"
ENTRY_POINT = "lerobot_blindfold.peg.env:PegInsertionEnv"
MAX_EPISODE_STEPS = 300


def register_gym_id() -> None:
    """Register the gym id unless ``lerobot_blindfold.registration`` already did (same entry point and limit).

    Run at import, so forkserver workers that unpickle a suite's env factory (defined here) have it too.
    """
    if GYM_ID not in gym.registry:
        gym.register(id=GYM_ID, entry_point=ENTRY_POINT, max_episode_steps=MAX_EPISODE_STEPS,
                     disable_env_checker=True)


register_gym_id()


def parse_shapes(text: str, what: str) -> tuple[str, ...]:
    """``"square,star"`` -> ("square", "star"); a clear error for unknown or repeated names."""
    names = tuple(s.strip() for s in str(text).split(",") if s.strip())
    bad = [s for s in names if s not in SHAPES]
    if bad or len(set(names)) != len(names):
        raise ValueError(f"{what}={text!r} is not valid: write distinct names, comma-separated, from {list(SHAPES)}")
    return names


def _features(image_size: int = 128, with_images: bool = True) -> dict[str, PolicyFeature]:
    feats = {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(6,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
    }
    if with_images:
        for cam in CAMERAS:
            feats[f"pixels/{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=(image_size, image_size, 3))
    return feats


def _features_map() -> dict[str, str]:
    return {ACTION: ACTION, "agent_pos": OBS_STATE, **{f"pixels/{c}": f"{OBS_IMAGES}.{c}" for c in CAMERAS}}


@EnvConfig.register_subclass("blindfold_peg")
@dataclass
class BlindfoldPegEnv(EnvConfig):
    """Peg insertion (Franka Panda, 10 shapes, two 128x128 wrist cameras, 6-DoF end-effector deltas at 10 Hz)."""

    recorder_source: ClassVar[str] = "lerobot_blindfold.record.peg_source:PegSource"  # what records it
    # The expert's moves are the whole action box, so the only baseline is "random". The blindfolded expert
    # works behind the hole mask: it must find the hole's yaw by feel.
    facts: ClassVar[GameFacts] = GameFacts(
        name=GAME, task="Insert the peg into the hole.", suites=("train_shapes", "unseen_shapes"),
        score=SUCCESS_SCORE, blindfold=HoleMaskConfig(), baselines=("random",),
        experts={"informed": "lerobot_blindfold.experts.peg:InformedPegExpert",
                 "blindfolded": "lerobot_blindfold.experts.peg:BlindfoldedPegExpert"},
        exploration="lerobot_blindfold.metrics:peg_rows",
        pretrain_frames="lerobot_blindfold.envs.peg_config:exploration_frames",
        exploration_labels=("yaw travelled / 2 pi", "yaw-histogram entropy (bits)"),
        score_text="insertion success rate (%)", episodes_text="attempts per shape and seed",
        exploration_text=" Coverage = yaw travelled / 2 pi; entropy of the yaw histogram (20 bins).",
    )

    task: str | None = "PegInsertion-v0"
    fps: int = 10
    """Control rate (Hz); also the env's ``control_hz`` (a divisor of 100)."""
    train_shapes: str = ",".join(TRAIN_SHAPES)
    """Shapes of the ``train_shapes`` suite (comma-separated); the paper's five: hexagon, star, square, plus,
    triangle."""
    unseen_shapes: str = "rest"
    """Shapes of the ``unseen_shapes`` suite; "rest": every shape not in train_shapes; "": no such suite."""
    clearance_mm: float = 1.0
    """Gap between peg and hole wall, per side (mm)."""
    max_steps: int = MAX_EPISODE_STEPS
    """Episode length limit (control steps)."""
    image_size: int = 128
    """Side of the wrist images (px)."""
    obs_type: str = "pixels_agent_pos"
    """"pixels_agent_pos" (wrist images + state) or "agent_pos" (state only)."""
    reset_xy_box_mm: float = 5.0
    """Side of the square box over the hole the start xy is drawn from (mm)."""
    reset_yaw_deg: float = 60.0
    """Start yaw uniform in +- this many degrees of the hole's."""
    hole_yaw_deg: float = 0.0
    """If > 0, the board's yaw is uniform in +- this (deg); the paper's board is fixed (0)."""
    success_depth_mm: float = 15.0
    """Insertion depth of the peg tip below the board top that counts as success (mm)."""
    board: str = "round"
    """"round": a disc 120 mm across, so nothing the hole mask leaves visible tells the hole's yaw (the default:
    a true blindfold); "square": a 120 mm square turned with the hole, whose edges give the yaw away, as the
    paper's square 3D-printed board in its bin would to its operator."""
    board_markers: bool = False
    """Print the sim board's eight ArUco markers on the board, for ``--blindfold.type=marker_hole_mask`` (the
    real-robot hole mask, tested here against the segmentation); use wrist images of 256 px or more."""
    features: dict[str, PolicyFeature] = field(default_factory=_features)
    features_map: dict[str, str] = field(default_factory=_features_map)

    def __post_init__(self) -> None:
        train = parse_shapes(self.train_shapes, "train_shapes")
        if not train:
            raise ValueError("train_shapes is empty; name at least one of " + ", ".join(SHAPES))
        if self.unseen_shapes.strip() != "rest":
            overlap = sorted(set(train) & set(parse_shapes(self.unseen_shapes, "unseen_shapes")))
            if overlap:
                raise ValueError(
                    f"train_shapes and unseen_shapes overlap in {overlap}; an unseen suite must hold only "
                    f"shapes never trained on (e.g. unseen_shapes=rest)"
                )
        if self.max_steps < 1:
            raise ValueError(f"max_steps={self.max_steps} must be >= 1 (control steps per episode)")
        if self.board not in BOARD_OUTLINES:
            raise ValueError(f"board={self.board!r} is not valid; choose one of {list(BOARD_OUTLINES)}")
        if self.obs_type not in ("pixels_agent_pos", "agent_pos"):
            raise ValueError(f"obs_type={self.obs_type!r} is not valid; choose 'pixels_agent_pos' or 'agent_pos'")
        self.features = _features(self.image_size, self.obs_type == "pixels_agent_pos")

    @property
    def train_shape_list(self) -> tuple[str, ...]:
        return parse_shapes(self.train_shapes, "train_shapes")

    @property
    def unseen_shape_list(self) -> tuple[str, ...]:
        if self.unseen_shapes.strip() == "rest":
            return tuple(s for s in SHAPES if s not in self.train_shape_list)
        return parse_shapes(self.unseen_shapes, "unseen_shapes")

    def suite_tasks(self) -> dict[str, tuple[str, ...]]:
        """Each suite's shapes in the order its episodes play them (the evaluation scores each shape)."""
        train, unseen = self.facts.suites
        return {train: self.train_shape_list, unseen: self.unseen_shape_list}

    def suites_text(self) -> str:
        """The suites as the report's title names them."""
        return (f"peg insertion, train shapes {', '.join(self.train_shape_list)}; "
                f"unseen shapes {', '.join(self.unseen_shape_list)}")

    @property
    def package_name(self) -> str:
        return "lerobot_blindfold"

    @property
    def gym_kwargs(self) -> dict:
        """Kwargs of every sub-env (the suites add ``shapes``)."""
        return {
            "clearance_mm": self.clearance_mm,
            "max_steps": self.max_steps,
            "image_size": self.image_size,
            "control_hz": self.fps,
            "obs_type": self.obs_type,
            "reset_xy_box_mm": self.reset_xy_box_mm,
            "reset_yaw_deg": self.reset_yaw_deg,
            "hole_yaw_deg": self.hole_yaw_deg,
            "success_depth_mm": self.success_depth_mm,
            "board": self.board,
            # Only when set: a new key in every description would make existing datasets refuse to resume and
            # the experiment's cached runs look changed.
            **({"board_markers": True} if self.board_markers else {}),
        }

    def make_suite(self, shapes: tuple[str, ...], n_envs: int, use_async_envs: bool = False) -> gym.vector.VectorEnv:
        """``n_envs`` envs cycling through ``shapes`` by reset seed."""
        register_gym_id()
        kwargs = {**self.gym_kwargs, "shapes": list(shapes)}

        def make() -> gym.Env:
            # LeRobot's own wrapper: a finished sub-env replays its ending (reward 0) instead of simulating the
            # next episode, which the rollout would throw away (and whose first step it would still count).
            return FreezeAfterEpisodeEnd(gym.make(GYM_ID, disable_env_checker=self.disable_env_checker,
                                                  max_episode_steps=self.max_steps, **kwargs))

        fns = [make for _ in range(n_envs)]
        mode = gym.vector.AutoresetMode.SAME_STEP
        if use_async_envs and n_envs > 1:
            return gym.vector.AsyncVectorEnv(fns, context="forkserver", autoreset_mode=mode)
        return gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        train, unseen = self.facts.suites
        suites = {train: {0: self.make_suite(self.train_shape_list, n_envs, use_async_envs)}}
        if self.unseen_shape_list:
            suites[unseen] = {0: self.make_suite(self.unseen_shape_list, n_envs, use_async_envs)}
        return suites


def exploration_frames(env_cfg: BlindfoldPegEnv, episodes_per_shape: int, episode_steps: int,
                       seed: int) -> dict:
    """The encoder-pretraining frames of ``env_cfg``'s training shapes (``peg.exploration.explore``), played
    in its env settings."""
    from lerobot_blindfold.peg.exploration import explore

    return explore(env_cfg.gym_kwargs, env_cfg.train_shape_list, episodes_per_shape, episode_steps, seed)
