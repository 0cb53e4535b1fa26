"""What every sim-backed LeRobot ``Robot`` of this package shares: a gymnasium env opened by ``connect()``, no
calibration, the env handed to informed experts (``privileged_env``) and the operator-view publishing switch a
blindfolded wrapper turns off. Subclasses say what the env is, its features, and how a step and a view look."""

from __future__ import annotations

from typing import Any

from lerobot.robots.robot import Robot


class SimRobot(Robot):
    def __init__(self, config: Any) -> None:
        super().__init__(config)
        self.config = config
        self.env: Any = None
        self.publish_views = True  # a blindfolded wrapper turns this off and publishes the masked view
        self.episode = 0
        self.steps = 0

    @property
    def is_connected(self) -> bool:
        return self.env is not None

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    @property
    def env_options(self) -> dict[str, Any]:
        return self.config.env_options

    @property
    def privileged_env(self) -> Any:
        """The sim, for informed experts (a real robot has none)."""
        return self.env

    def _require(self) -> Any:
        if self.env is None:
            raise RuntimeError(f"{self.name} is not connected; call connect() first")
        return self.env

    def disconnect(self) -> None:
        if self.env is not None:
            self.env.close()
        self.env = None
