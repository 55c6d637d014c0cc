"""Settings of the recorder service (loaded by :func:`bikvil_shared.settings.load`).

Variables: ``BIKVIL_RECORDER_<FIELD>`` and ``BIKVIL_RECORDER_<GROUP>_<FIELD>`` (e.g.
``BIKVIL_RECORDER_ROTATION_FLUSH_S``), a settings file in ``BIKVIL_RECORDER_SETTINGS``, and the short names the
compose file and the README use:

| variable | setting | default |
|---|---|---|
| ``BIKVIL_RECORD_DIR`` | ``dir`` | ``$BIKVIL_DATA_DIR/recordings`` |
| ``BIKVIL_RECORD_MAX_MB`` | ``rotation.max_bytes`` (MiB) | 512 |
| ``BIKVIL_RECORD_MAX_AGE_S`` | ``rotation.max_age_s`` | 3600 |
| ``BIKVIL_RECORD_FLUSH_S`` | ``rotation.flush_s`` | 2 |
| ``BIKVIL_RECORD_KEEP_MB`` | ``retention.keep_bytes`` (MiB, 0 = no limit) | 4096 |
| ``BIKVIL_RECORD_KEEP_AGE_S`` | ``retention.keep_age_s`` (0 = no limit) | 604800 (7 days) |
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from bikvil_shared import settings, topics
from bikvil_shared.config import data_dir

from .mcapio import RotationSettings
from .retention import RetentionSettings

MIB = 1024 * 1024


def _mib(text: str) -> int:
    return int(float(text) * MIB)


ALIASES = {
    "BIKVIL_RECORD_DIR": "dir",
    "BIKVIL_RECORD_MAX_MB": ("rotation.max_bytes", _mib),
    "BIKVIL_RECORD_MAX_AGE_S": "rotation.max_age_s",
    "BIKVIL_RECORD_FLUSH_S": "rotation.flush_s",
    "BIKVIL_RECORD_KEEP_MB": ("retention.keep_bytes", _mib),
    "BIKVIL_RECORD_KEEP_AGE_S": "retention.keep_age_s",
}


@dataclass
class RecorderSettings:
    """What the recorder records, where, when it starts a new file and how much it keeps."""

    dir: str = ""                      #: output folder; empty = ``$BIKVIL_DATA_DIR/recordings``
    key: str = topics.EVERYTHING       #: key expression recorded
    rotation: RotationSettings = field(default_factory=RotationSettings)
    retention: RetentionSettings = field(default_factory=RetentionSettings)

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None, **override) -> "RecorderSettings":
        """From the environment (see the module doc); ``override`` wins; ValueError names a bad variable."""
        e = os.environ if env is None else env
        s = settings.load(cls, "recorder", e, aliases=ALIASES, **override)
        if not s.dir:
            s.dir = str(data_dir(e) / "recordings")
        s.check()
        return s

    def check(self) -> None:
        r, k = self.rotation, self.retention
        for name, v in (("rotation.max_bytes (BIKVIL_RECORD_MAX_MB)", r.max_bytes),
                        ("rotation.max_age_s (BIKVIL_RECORD_MAX_AGE_S)", r.max_age_s),
                        ("rotation.flush_s (BIKVIL_RECORD_FLUSH_S)", r.flush_s),
                        ("rotation.chunk_size", r.chunk_size), ("retention.check_s", k.check_s)):
            if not v > 0:
                raise ValueError(f"recorder setting {name} must be > 0, got {v}")
        for name, v in (("retention.keep_bytes (BIKVIL_RECORD_KEEP_MB)", k.keep_bytes),
                        ("retention.keep_age_s (BIKVIL_RECORD_KEEP_AGE_S)", k.keep_age_s)):
            if v < 0:
                raise ValueError(f"recorder setting {name} must be >= 0 (0 = no limit), got {v}")

    @property
    def out(self) -> Path:
        return Path(self.dir)
