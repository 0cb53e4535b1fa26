"""The one home of this package's changes to LeRobot's behaviour, applied when a plugin registers.

Each patch names the LeRobot version it was written against, says why it is needed, and checks that its target
still exists: a moved target gives a warning and leaves LeRobot as it is (never a crash).

- ``frame_table``: LeRobot 0.6.1 reads every training window frame by frame through ``datasets``' Python
  formatting (a deep copy of the features per column access, one PNG decode per frame): 11.7 ms per 8-step window
  of 64x64 frames on one core, 43% of a maze-quick training step. Image datasets whose decoded size is under
  ``LEROBOT_BLINDFOLD_FRAME_TABLE_MB`` (default: a quarter of the memory available) are decoded once per process into tensors (frames kept as
  uint8) and windows are read by tensor indexing; every item is bit-identical to LeRobot's (tested). Larger,
  video, depth or non-tensor datasets keep LeRobot's path.
- ``plugin_errors``: LeRobot's ``parser.wrap`` prints draccus's ``DecodingError`` as one ``error:`` line, but a
  config's own ``__post_init__`` check (``--policy.history=0``, ``--env.train_levels=10:5``) reaches the user as
  "Couldn't instantiate class ..." after a long traceback. ``draccus.parse`` is wrapped so that such a
  ``ValueError`` raised by this project's configs becomes a ``DecodingError`` carrying its own message, which
  LeRobot then prints as the last line and exits 1 (other errors pass unchanged).
- ``level_ranges_literal``: draccus reads every CLI value as YAML 1.1, which turns ``--env.train_levels=10:20``
  into the base-60 integer 620. The int resolver of draccus's YAML loaders loses its base-60 branch; no LeRobot
  option is written that way. (Upstream: draccus would need a YAML 1.2 loader.)
- ``rebind`` (used by the ``blindfolded`` robot and the ``blindfold_keyboard`` teleoperator, between their
  connect and disconnect): ``lerobot-record`` shows the operator the very observation it records and starts a
  global key listener on the arrow keys the games use. Both are module globals of
  ``lerobot.scripts.lerobot_record`` looked up at call time (``log_visualization_data``,
  ``init_keyboard_listener``), so the robot rebinds the first to show masked images, the teleoperator the second
  to keep the arrows for the game. LeRobot would need an operator-view hook in ``record_loop`` to drop them.
- ``episode_chunks``: ``blindfolded_bc --policy.train_memory=episode`` trains the GRU on consecutive chunks of whole
  demonstrations with its state carried (truncated BPTT), which needs batches whose row ``l`` continues row ``l`` of
  the previous batch. LeRobot 0.6.1's ``lerobot-train`` always draws independent windows (``EpisodeAwareSampler``,
  built inside ``train()`` with no hook). The name it imports is replaced by a factory that asks the sampler a
  policy type registered (``register_sampler``; ``blindfolded_bc`` registers its ``EpisodeChunkSampler``, same
  interface and resume contract, for ``train_memory="episode"``) and builds LeRobot's own for every other policy
  and setting. The lanes per step are ``train()``'s ``cfg.batch_size`` x its accelerator's processes, read from
  the calling frame because the sampler's arguments do not carry them. (Upstream: a ``make_sampler`` hook on
  ``PreTrainedConfig``.)
- ``gym_hil_mujoco4`` (applied only by who runs gym-hil's own envs: ``benchmarks/peg_speed.py``, its reference):
  gym-hil 0.1.14's operational-space controller calls ``mj_fullM(model, M, data.qM)``, which MuJoCo 4 replaced by
  ``mj_fullM(model, data, M)``; exactly that call is adapted, nothing else. Our peg env only loads gym-hil's
  Panda model, so plugins never need it. (Upstream: a gym-hil release for MuJoCo >= 3.9.)
"""

from __future__ import annotations

import logging
import os
import re
import sys
import warnings
from collections.abc import Callable
from typing import Any

import torch

log = logging.getLogger(__name__)
TESTED_LEROBOT = "0.6.1"
_APPLIED: set[str] = set()


class FrameTable:
    """A ``datasets.Dataset`` (with LeRobot's torch transform) held as tensors: the row, column and row-list
    lookups ``DatasetReader`` makes, answered by indexing; anything else goes to the wrapped dataset."""

    CHUNK = 1024

    def __init__(self, dataset: Any, columns: dict[str, torch.Tensor], images: set[str]) -> None:
        self._dataset = dataset
        self._columns = columns
        self._images = images

    @classmethod
    def build(cls, dataset: Any, budget_bytes: int) -> FrameTable | None:
        """The table, or None when the dataset holds something it does not keep exactly or is over budget."""
        from PIL import Image

        n = len(dataset)
        if n == 0:
            return None
        first = dataset[0]
        images = set()
        for key, value in first.items():
            if not isinstance(value, torch.Tensor):
                return None  # strings, dicts, None: LeRobot's path
            if value.dtype == torch.float32 and value.ndim == 3 and value.shape[0] == 3:
                raw = dataset.with_format(None)[0][key]
                if not isinstance(raw, Image.Image) or raw.mode != "RGB":
                    return None
                images.add(key)
        size = sum(int(v.numel()) * (1 if k in images else v.element_size()) for k, v in first.items()) * n
        if size > budget_bytes:
            return None
        parts: dict[str, list[torch.Tensor]] = {k: [] for k in first}
        for start in range(0, n, cls.CHUNK):
            batch = dataset[start : min(n, start + cls.CHUNK)]
            for key in parts:
                block = torch.stack(batch[key])
                if key in images:  # ToTensor's x / 255, stored back as the exact uint8
                    block = block.mul(255).round_().to(torch.uint8)
                parts[key].append(block)
        return cls(dataset, {k: torch.cat(v) for k, v in parts.items()}, images)

    def _value(self, key: str, index: Any) -> torch.Tensor:
        value = self._columns[key][index]
        if key in self._images:
            value = value.to(torch.float32).div(255)  # ToTensor's own conversion: bit-identical
        return value

    def __len__(self) -> int:
        return len(self._dataset)

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, str):
            return _Column(self, key)
        if isinstance(key, (int, torch.Tensor)) or hasattr(key, "__index__"):
            return {k: self._value(k, int(key)) for k in self._columns}
        if isinstance(key, (list, tuple)):
            index = torch.as_tensor(list(key), dtype=torch.long)
            return {k: list(self._value(k, index).unbind(0)) for k in self._columns}
        return self._dataset[key]

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["_dataset"], name)


class _Column:
    def __init__(self, table: FrameTable, key: str) -> None:
        self.table, self.key = table, key

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, (list, tuple)):
            return list(self.table._value(self.key, torch.as_tensor(list(index), dtype=torch.long)).unbind(0))
        return self.table._value(self.key, index)

    def __len__(self) -> int:
        return len(self.table)


def default_frame_table_bytes() -> int:
    """A quarter of the memory available now (``MemAvailable``; 1 GiB where it cannot be read): the paper's 20
    demonstrations per level make blindfolded maze datasets of ~105k frames, 1.3 GB decoded, and read frame by
    frame they spent 67% of each training step loading (a fixed 1 GiB budget left them on LeRobot's path). Two
    workers side by side each take a quarter of what the other left."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024 // 4
    except OSError:
        pass
    return 2**30


def _frame_table() -> None:
    from lerobot.datasets.dataset_reader import DatasetReader

    original = DatasetReader.get_item
    if getattr(original, "_blindfold_frame_table", False):
        return

    def get_item(self: Any, idx: Any) -> dict:
        if not getattr(self, "_blindfold_table_tried", False):
            self._blindfold_table_tried = True
            setting = os.environ.get("LEROBOT_BLINDFOLD_FRAME_TABLE_MB")
            budget = int(float(setting) * 2**20) if setting else default_frame_table_bytes()
            if self.hf_dataset is not None and not self._meta.video_keys and budget > 0:
                table = FrameTable.build(self.hf_dataset, budget)
                if table is not None:
                    self.hf_dataset = table
        return original(self, idx)

    get_item._blindfold_frame_table = True  # type: ignore[attr-defined]
    DatasetReader.get_item = get_item


def _raised_here(err: BaseException) -> bool:
    """Whether `err` was raised by this project's code (a plugin config's own validation)."""
    tb = err.__traceback__
    last = None
    while tb is not None:
        last, tb = tb, tb.tb_next
    return last is not None and "lerobot_blindfold" in last.tb_frame.f_code.co_filename


def config_error(err: BaseException) -> BaseException:
    """The error behind one draccus raised: the first ValueError down its ``__cause__`` chain (a config's own check,
    which draccus wraps once per nesting level under a message of its own), else the innermost cause."""
    cause = err
    while cause.__cause__ is not None and not isinstance(cause, ValueError):
        cause = cause.__cause__
    return cause


def _plugin_errors() -> None:
    import draccus
    from draccus.utils import DecodingError, ParsingError

    original = draccus.parse
    if getattr(original, "_blindfold_plugin_errors", False):
        return

    def parse(*args: Any, **kwargs: Any) -> Any:
        try:
            return original(*args, **kwargs)
        except ParsingError as err:
            cause: BaseException | None = err.__cause__  # draccus wraps once per nesting level
            while cause is not None:
                if isinstance(cause, ValueError) and not isinstance(cause, ParsingError) and _raised_here(cause):
                    raise DecodingError((), str(cause)) from cause
                cause = cause.__cause__
            raise

    parse._blindfold_plugin_errors = True  # type: ignore[attr-defined]
    draccus.parse = parse


_YAML_INT = "tag:yaml.org,2002:int"
# YAML 1.1's int pattern without its base-60 branch ("10:20" would otherwise be read as 620).
_INT_NO_SEXAGESIMAL = re.compile(
    r"^(?:[-+]?0b[0-1_]+|[-+]?0[0-7_]+|[-+]?(?:0|[1-9][0-9_]*)|[-+]?0x[0-9a-fA-F_]+)$"
)


def _level_ranges_literal() -> None:
    """Make LeRobot's CLI (draccus, which reads every value as YAML) keep ``--env.train_levels=10:20`` a string.

    YAML 1.1 resolves ``a:b`` with ``b < 60`` as a base-60 integer; no LeRobot option is written that way, so
    dropping that branch of the int resolver only stops level ranges from being silently rewritten.
    """
    from draccus.parsers import yaml_loader
    for loader in (yaml_loader.SafeLoaderWithInclusion, yaml_loader.FullLoaderWithInclusion):
        resolvers = {}
        for first, entries in loader.yaml_implicit_resolvers.items():
            kept = [(tag, rx) for tag, rx in entries if tag != _YAML_INT]
            if len(kept) != len(entries):
                kept.append((_YAML_INT, _INT_NO_SEXAGESIMAL))
            resolvers[first] = kept
        loader.yaml_implicit_resolvers = resolvers


# policy type -> make(policy_config, lanes, dataset_from_indices, dataset_to_indices, **sampler_kwargs): a sampler
# for lerobot-train, or None for LeRobot's own (see ``episode_chunks``); a policy package registers its own.
SAMPLERS: dict[str, Callable[..., Any]] = {}


def register_sampler(policy_type: str, make: Callable[..., Any]) -> None:
    """Let ``lerobot-train`` draw `policy_type`'s batches from ``make(...)`` (when it returns a sampler)."""
    SAMPLERS[policy_type] = make


def _episode_chunks() -> None:
    import lerobot.datasets as datasets_pkg

    original = datasets_pkg.EpisodeAwareSampler
    if getattr(original, "_blindfold_episode_chunks", False):
        return

    def episode_aware_sampler(dataset_from_indices: Any, dataset_to_indices: Any, **kwargs: Any) -> Any:
        caller = sys._getframe(1).f_locals  # lerobot_train.train(): its cfg and accelerator
        cfg = caller.get("cfg")
        make = SAMPLERS.get(getattr(getattr(cfg, "policy", None), "type", None))
        if make is not None:
            processes = int(getattr(caller.get("accelerator"), "num_processes", 1) or 1)
            sampler = make(cfg.policy, cfg.batch_size * processes, dataset_from_indices, dataset_to_indices, **kwargs)
            if sampler is not None:
                return sampler
        return original(dataset_from_indices, dataset_to_indices, **kwargs)

    episode_aware_sampler._blindfold_episode_chunks = True  # type: ignore[attr-defined]
    datasets_pkg.EpisodeAwareSampler = episode_aware_sampler
    train_module = sys.modules.get("lerobot.scripts.lerobot_train")
    if train_module is not None:
        if train_module.__dict__.get("EpisodeAwareSampler") is not original:
            raise AttributeError("lerobot.scripts.lerobot_train.EpisodeAwareSampler is not LeRobot's sampler")
        train_module.EpisodeAwareSampler = episode_aware_sampler


PATCHES = {"frame_table": _frame_table, "plugin_errors": _plugin_errors, "level_ranges_literal": _level_ranges_literal,
           "episode_chunks": _episode_chunks}


def rebind(module_name: str, name: str, make: Callable[[Any], Any]) -> Callable[[], None] | None:
    """Replace the global ``name`` of the loaded module ``module_name`` by ``make(original)`` for as long as the
    caller needs (a robot between connect and disconnect); returns the undo, or None when the module is not
    loaded or has no such name (then LeRobot is left as it is, with a warning if the module is loaded)."""
    module = sys.modules.get(module_name)
    if module is None:
        return None
    original = module.__dict__.get(name)
    if original is None:
        warnings.warn(f"lerobot_blindfold: {module_name}.{name} not found (written for lerobot {TESTED_LEROBOT}); "
                      "left as it is", stacklevel=2)
        return None
    module.__dict__[name] = make(original)

    def undo() -> None:
        module.__dict__[name] = original

    return undo


def gym_hil_mujoco4() -> bool:
    """Let gym-hil's opspace controller run on MuJoCo 4; False (with a warning) when its target moved."""
    import importlib

    import mujoco

    try:
        ops = importlib.import_module("gym_hil.controllers.opspace")
        env_mod = importlib.import_module("gym_hil.mujoco_gym_env")
    except ImportError as e:
        warnings.warn(f"lerobot_blindfold: gym-hil patch skipped ({e})", stacklevel=2)
        return False
    if getattr(env_mod, "_lerobot_blindfold_patched", False):
        return True
    if not hasattr(env_mod, "opspace") or not hasattr(ops, "mujoco"):
        warnings.warn("lerobot_blindfold: gym-hil's opspace moved; its envs are left unpatched", stacklevel=2)
        return False

    class _Inertia:
        def __init__(self, data: mujoco.MjData) -> None:
            self.data = data

    class _Data:
        def __init__(self, data: mujoco.MjData) -> None:
            self._data = data

        def __getattr__(self, name: str) -> Any:
            return _Inertia(self._data) if name == "qM" else getattr(self._data, name)

    class _Mujoco:
        def __getattr__(self, name: str) -> Any:
            fn = getattr(mujoco, name)
            if name == "mj_fullM":
                return lambda model, dst, inertia: mujoco.mj_fullM(model, inertia.data, dst)
            if not callable(fn):
                return fn
            return lambda *args, **kw: fn(*[a._data if isinstance(a, _Data) else a for a in args], **kw)

    original = env_mod.opspace
    ops.mujoco = _Mujoco()
    env_mod.opspace = lambda *args, data, **kw: original(*args, data=_Data(data), **kw)
    env_mod._lerobot_blindfold_patched = True
    return True


def apply() -> None:
    """Apply every patch once; warn (and skip it) when its target is not where LeRobot TESTED_LEROBOT had it."""
    from importlib.metadata import version

    installed = version("lerobot")
    for name, patch in PATCHES.items():
        if name in _APPLIED:
            continue
        try:
            patch()
        except (ImportError, AttributeError) as err:
            warnings.warn(f"lerobot_blindfold: patch {name!r} skipped on lerobot {installed} (written for "
                          f"{TESTED_LEROBOT}): {err}", stacklevel=2)
            continue
        _APPLIED.add(name)
