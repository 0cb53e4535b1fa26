"""``--blindfold.type=...`` for the command line: a draccus choice that builds the processor steps."""

from __future__ import annotations

import abc
from dataclasses import dataclass, replace

import draccus
from lerobot.processor import DataProcessorPipeline, ProcessorStep

from lerobot_blindfold.peg import GAME as PEG
from lerobot_blindfold.procgen.gym_env import REDUCED_ACTIONS

from .markers import COVERS, FALLBACKS, SIM_WRIST_CAMERAS, SIM_WRIST_FOVY, load_board, load_calibration
from .steps import HoleMaskBlindfold, LocalViewBlindfold, MarkerHoleMaskBlindfold, NoBlindfold, NoiseBlindfold

PROCGEN_GAMES = tuple(REDUCED_ACTIONS)  # games without a board (no hole to mask)


@dataclass
class BlindfoldConfig(draccus.ChoiceRegistry, abc.ABC):
    """What the operator is allowed to see."""

    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)

    @abc.abstractmethod
    def steps(self, game: str) -> list[ProcessorStep]:
        """The processor steps for ``game`` (an env config's ``facts.name``: maze, heist, peg, ...)."""

    def completed(self, own: BlindfoldConfig) -> BlindfoldConfig:
        """This blindfold in a game whose own blindfold (its env config's ``facts.blindfold``) is ``own``: what it
        leaves to the game taken from there. Only a local view leaves something, its radius."""
        return self

    def pipeline(self, game: str) -> DataProcessorPipeline:
        """A pipeline from an observation dict to the operator's observation dict."""
        return DataProcessorPipeline(
            steps=self.steps(game),
            name="blindfold",
            to_transition=lambda obs: {"observation": obs},
            to_output=lambda transition: transition["observation"],
        )


@BlindfoldConfig.register_subclass("none")
@dataclass
class NoBlindfoldConfig(BlindfoldConfig):
    def steps(self, game: str) -> list[ProcessorStep]:
        return [NoBlindfold()]


@BlindfoldConfig.register_subclass("local_view")
@dataclass
class LocalViewConfig(BlindfoldConfig):
    radius: float | None = None
    """Visible disc radius as a fraction of the frame width; None: the game's own, the radius of its env config's
    ``facts.blindfold`` (maze 1/8, heist 1/6: the authors' GUI), filled in by ``completed`` (the recorder, the
    robots and the experiment's arms call it through ``envs.configs.game_blindfold`` or the game's facts)."""

    def __post_init__(self) -> None:
        if self.radius is not None:  # the step holds the one rule for a radius; a bad flag stops here, early
            LocalViewBlindfold(radius=self.radius)

    def completed(self, own: BlindfoldConfig) -> BlindfoldConfig:
        if self.radius is None and isinstance(own, LocalViewConfig) and own.radius is not None:
            return replace(self, radius=own.radius)
        return self

    def steps(self, game: str) -> list[ProcessorStep]:
        if self.radius is None:
            raise ValueError(f"local_view has no radius for {game!r}: give one (radius=R), or the game's own if its "
                             "blindfold is a local view (lerobot_blindfold.envs.configs.game_blindfold)")
        return [LocalViewBlindfold(radius=self.radius)]


@BlindfoldConfig.register_subclass("noise")
@dataclass
class NoiseConfig(BlindfoldConfig):
    max_noise: int = 100
    """Per-pixel noise U[0, max_noise] (the paper: 0, 100, 170, 200)."""
    seed: int = 0
    """Noise seed (the recorder offsets it per episode)."""

    def __post_init__(self) -> None:
        if not 0 <= self.max_noise <= 255:
            raise ValueError(f"--blindfold.max_noise={self.max_noise!r} must be in [0, 255]")

    def steps(self, game: str) -> list[ProcessorStep]:
        return [NoiseBlindfold(max_noise=self.max_noise, seed=self.seed)]


@BlindfoldConfig.register_subclass("hole_mask")
@dataclass
class HoleMaskConfig(BlindfoldConfig):
    max_noise: int = 0
    """Optional noise on top of the hole mask (0: none)."""

    def __post_init__(self) -> None:
        if not 0 <= self.max_noise <= 255:
            raise ValueError(f"--blindfold.max_noise={self.max_noise!r} must be in [0, 255]")

    def steps(self, game: str) -> list[ProcessorStep]:
        if game != PEG:
            raise ValueError(f"hole_mask is for the peg insertion env, not {game!r}; use local_view or noise")
        steps: list[ProcessorStep] = [HoleMaskBlindfold()]
        if self.max_noise:
            steps.append(NoiseBlindfold(max_noise=self.max_noise))
        return steps


@BlindfoldConfig.register_subclass("marker_hole_mask")
@dataclass
class MarkerHoleMaskConfig(BlindfoldConfig):
    """The hole mask from fiducial markers on the board: a real robot's cameras, or the sim with
    ``--env.board_markers=true`` (see ``blindfolds/markers.py``)."""

    board: str | None = None
    """YAML board description (markers and the hole's disc); None: the sim board, as printed by
    ``lerobot-blindfold-calibrate sheet``."""
    calibration: str | None = None
    """YAML intrinsics per camera, written by ``lerobot-blindfold-calibrate camera``."""
    fovy_deg: float | None = None
    """Instead of a calibration: a distortion-free pinhole of this vertical field of view for every camera (in
    the peg sim for its wrist cameras only); left out in the peg sim, their 60 deg."""
    margin_mm: float = 0.5
    """Painted beyond the hole's disc (mm on the board); raise it for a rougher calibration."""
    margin_px: float = 1.0
    """And this many pixels more (corner noise, pixel edges)."""
    hold_frames: int = 3
    """Frames without a pose that reuse the last pose before the fallback."""
    hold_growth_mm: float = 15.0
    """The margin grows this much per frame without a pose (the camera moves meanwhile): sized for the sim's
    fastest descent at 10 frames/s, which moves the disc by up to 11.6 mm a frame; at 30 fps a third will do."""
    fallback: str = "frame"
    """After hold_frames (or before any pose): "frame" paints the whole frame, "board" the board's disc."""
    min_markers: int = 2
    """Markers needed for a pose (a lone small marker's pose can flip between two solutions; more pin it)."""
    max_reproj_px: float = 2.0
    """A pose whose marker corners reproject farther than this (RMS, px) is not trusted."""
    cover: str = "disc_and_markers"
    """"disc_and_markers" also paints the markers (they turn with the board and would tell the hole's yaw);
    "disc": the hole's disc only."""
    max_noise: int = 0
    """Optional noise on top of the mask (0: none)."""

    def __post_init__(self) -> None:
        if self.cover not in COVERS:
            raise ValueError(f"--blindfold.cover={self.cover!r} is not valid; choose one of {list(COVERS)}")
        if self.fallback not in FALLBACKS:
            raise ValueError(f"--blindfold.fallback={self.fallback!r} is not valid; choose one of {list(FALLBACKS)}")
        if self.calibration is not None and self.fovy_deg is not None:
            raise ValueError("give --blindfold.calibration or --blindfold.fovy_deg, not both")
        if not 0 <= self.max_noise <= 255:
            raise ValueError(f"--blindfold.max_noise={self.max_noise!r} must be in [0, 255]")
        # Checked here, so that a bad flag stops the command line before any robot or dataset is touched.
        for name in ("margin_mm", "margin_px", "hold_frames", "hold_growth_mm"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"--blindfold.{name}={getattr(self, name)!r} must be >= 0")
        if not self.min_markers >= 1:
            raise ValueError(f"--blindfold.min_markers={self.min_markers!r} must be >= 1 (markers for a pose)")
        if not self.max_reproj_px > 0:
            raise ValueError(f"--blindfold.max_reproj_px={self.max_reproj_px!r} must be > 0 (pixels)")
        if self.fovy_deg is not None and not 0 < self.fovy_deg < 180:
            raise ValueError(f"--blindfold.fovy_deg={self.fovy_deg!r} must be in (0, 180) degrees")

    def steps(self, game: str) -> list[ProcessorStep]:
        if game in PROCGEN_GAMES:
            raise ValueError(f"marker_hole_mask is for the peg board (sim or real robot), not {game!r}; "
                             "use local_view or noise")
        cameras, fovy, fovy_keys = None, self.fovy_deg, None
        if game == PEG:
            # Only the sim's wrist cameras have this field of view; anything else (the front render) has no
            # intrinsics and is painted whole: a wrong lens would place the disc off the hole.
            fovy_keys = list(SIM_WRIST_CAMERAS)
        if self.calibration is not None:
            cameras = {k: v.to_dict() for k, v in load_calibration(self.calibration).items()}
        elif fovy is None and game == PEG:
            fovy = SIM_WRIST_FOVY  # the sim's wrist cameras, exactly
        elif fovy is None:
            raise ValueError("marker_hole_mask needs the cameras' intrinsics: --blindfold.calibration=FILE (from "
                             "`lerobot-blindfold-calibrate camera`) or --blindfold.fovy_deg=DEG")
        steps: list[ProcessorStep] = [MarkerHoleMaskBlindfold(
            board=load_board(self.board).to_dict(), cameras=cameras, fovy_deg=fovy, fovy_keys=fovy_keys,
            margin_mm=self.margin_mm, margin_px=self.margin_px, hold_frames=self.hold_frames,
            hold_growth_mm=self.hold_growth_mm, fallback=self.fallback, min_markers=self.min_markers,
            max_reproj_px=self.max_reproj_px, cover=self.cover)]
        if self.max_noise:
            steps.append(NoiseBlindfold(max_noise=self.max_noise))
        return steps
