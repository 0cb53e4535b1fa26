"""Every LeRobot env config the package defines (importing this module registers them), and the lookup of a game's
env config, facts and own blindfold settings among all registered ones, a user's included."""

from __future__ import annotations

from lerobot.envs.configs import EnvConfig

from lerobot_blindfold.blindfolds.config import BlindfoldConfig, LocalViewConfig
from lerobot_blindfold.envs.facts import GameFacts
from lerobot_blindfold.envs.peg_config import BlindfoldPegEnv
from lerobot_blindfold.envs.procgen_configs import BlindfoldHeistEnv, BlindfoldMazeEnv

__all__ = ["BlindfoldHeistEnv", "BlindfoldMazeEnv", "BlindfoldPegEnv", "env_class", "facts_of", "game_blindfold",
           "game_envs"]


def game_envs() -> dict[str, type]:
    """Every registered LeRobot env config that states its facts, by game name (a user's registered ones too)."""
    out: dict[str, type] = {}
    for cls in EnvConfig.get_known_choices().values():
        facts = getattr(cls, "facts", None)
        if isinstance(facts, GameFacts):
            out.setdefault(facts.name, cls)
    return out


def env_class(game: str) -> type:
    """The env config class of ``game``; a one-line error naming the games there are."""
    envs = game_envs()
    if game not in envs:
        raise ValueError(f"game={game!r} is not valid; choose one of {list(envs)}")
    return envs[game]


def facts_of(env_type: str) -> GameFacts | None:
    """The facts of a registered ``--env.type`` (None: no such type, or one without facts)."""
    cls = EnvConfig.get_known_choices().get(env_type)
    facts = getattr(cls, "facts", None)
    return facts if isinstance(facts, GameFacts) else None


def game_blindfold(blindfold: BlindfoldConfig, game: str) -> BlindfoldConfig:
    """``blindfold`` as it applies to ``game`` (``BlindfoldConfig.completed`` by the game's facts' blindfold): a
    local view without a radius (``--blindfold.type=local_view``) takes the game's own; a one-line error naming
    the games that have one (a real robot, ``game="robot"``, has none)."""
    envs = game_envs()
    done = blindfold.completed(envs[game].facts.blindfold) if game in envs else blindfold
    if isinstance(done, LocalViewConfig) and done.radius is None:
        games = sorted(g for g, cls in envs.items() if done.completed(cls.facts.blindfold).radius is not None)
        raise ValueError(f"local_view has no default radius for {game!r}; games with one: {games}")
    return done
