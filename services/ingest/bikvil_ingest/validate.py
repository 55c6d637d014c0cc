"""Checking an upload before anything is stored (pure: bytes in, a summary or an IngestError out).

An upload is either a **demo bundle** (a zip with ``meta.json``) or a **trajectory** ``.npz`` (a zip of
``.npy`` members). Both are zips, so both first pass the archive checks:

- zip-slip: no member name that is absolute, has a drive letter or backslash, or a ``..`` component; no symlinks;
- decompression bomb: at most ``max_members`` members, declared total ≤ ``max_unpacked_bytes``, no member
  (above ``ratio_floor_bytes``) compressing better than ``max_member_ratio`` : 1; Python's zipfile never
  inflates past a member's declared size, and each member's CRC is verified by reading it through.
"""
from __future__ import annotations

import hashlib
import io
import stat
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import PurePosixPath

from bikvil_proto.demo import HAND_NAMES
from bikvil_shared import trajectory
from bikvil_shared.topics import check_name

from .errors import IngestError, bad
from .settings import IngestSettings


@dataclass
class Checked:
    """A valid upload: what it is and what it holds."""

    kind: str                      # "bundle" | "trajectory"
    task: str
    sha256: str
    size: int
    filename: str
    name: str = ""                 # the demo name the file itself gives (meta), if any
    n_frames: int = 0
    objects: list[str] = field(default_factory=list)
    hands: list[str] = field(default_factory=list)
    has_hand_keypoints: bool = False


def check_task(task: str | None) -> str:
    if task is None or task == "":
        raise bad("missing_field", "form field 'task' is missing or empty", "task")
    try:
        return check_name("task", task)
    except ValueError as e:
        raise bad("bad_task", str(e), "task") from None


def check_archive(data: bytes, filename: str, s: IngestSettings) -> zipfile.ZipFile:
    """Open ``data`` as a zip and run the zip-slip and bomb checks; the open ZipFile on success."""
    if not data:
        raise bad("empty_file", f"{filename}: the file is empty", filename)
    if len(data) > s.max_upload_bytes:
        raise IngestError(413, "too_large", f"{filename}: {len(data)} bytes exceeds the limit of "
                          f"{s.max_upload_bytes} bytes", filename)
    if not data.startswith(b"PK"):
        raise bad("not_an_archive", f"{filename}: neither a zip demo bundle nor a .npz trajectory "
                  f"(starts with {data[:8]!r})", filename)
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
        infos = zf.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError) as e:
        raise bad("bad_archive", f"{filename}: not a readable zip (truncated or corrupt: {e})", filename) from None
    if len(infos) > s.max_members:
        raise bad("too_many_members", f"{filename}: {len(infos)} members, at most {s.max_members} allowed", filename)
    total = 0
    for info in infos:
        name = info.filename
        where = f"{filename}:{name}"
        p = PurePosixPath(name)
        if (name.startswith(("/", "\\")) or "\\" in name or (len(name) > 1 and name[1] == ":")
                or ".." in p.parts or "\x00" in name):
            raise bad("unsafe_path", f"{where}: member path escapes the archive (zip-slip)", where)
        mode = info.external_attr >> 16
        if stat.S_ISLNK(mode):
            raise bad("unsafe_path", f"{where}: symbolic links are not allowed in an archive", where)
        total += info.file_size
        if total > s.max_unpacked_bytes:
            raise IngestError(413, "decompression_bomb", f"{filename}: members unpack to more than "
                              f"{s.max_unpacked_bytes} bytes", filename)
        if info.file_size > s.ratio_floor_bytes and info.file_size > s.max_member_ratio * max(info.compress_size, 1):
            raise IngestError(413, "decompression_bomb", f"{where}: compression ratio "
                              f"{info.file_size / max(info.compress_size, 1):.0f}:1 exceeds "
                              f"{s.max_member_ratio:.0f}:1", where)
    for info in infos:  # read each member through: CRC and truncation show up here
        try:
            with zf.open(info) as f:
                while f.read(1 << 20):
                    pass
        except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, NotImplementedError,
                RuntimeError) as e:
            where = f"{filename}:{info.filename}"
            raise bad("bad_archive", f"{where}: corrupt member ({e})", where) from None
    return zf


def _is_npz(zf: zipfile.ZipFile, filename: str) -> bool:
    names = [n for n in zf.namelist() if not n.endswith("/")]
    if filename.lower().endswith(".npz"):
        return True
    return bool(names) and all(n.endswith(".npy") for n in names) and "meta.json" not in names


def check_upload(task: str | None, filename: str, data: bytes, s: IngestSettings) -> Checked:
    """Validate an upload completely; :class:`Checked` or :class:`IngestError` (4xx, names the problem)."""
    task = check_task(task)
    filename = PurePosixPath((filename or "upload").replace("\\", "/")).name or "upload"
    zf = check_archive(data, filename, s)
    sha = hashlib.sha256(data).hexdigest()
    if _is_npz(zf, filename):
        return _check_trajectory(task, filename, data, sha)
    return _check_bundle(task, filename, data, sha)


def _check_trajectory(task: str, filename: str, data: bytes, sha: str) -> Checked:
    try:
        d = trajectory.load(data, where=filename)
    except trajectory.TrajectoryError as e:
        raise bad("bad_trajectory", str(e), filename) from None
    if d.task != task:
        raise bad("task_mismatch", f"{filename}: meta says task {d.task!r} but the form field task is {task!r}",
                  "task")
    return Checked(kind="trajectory", task=task, sha256=sha, size=len(data), filename=filename, name=d.demo,
                   n_frames=d.T, objects=sorted(d.points), hands=sorted(d.hands), has_hand_keypoints=bool(d.hands))


def _check_bundle(task: str, filename: str, data: bytes, sha: str) -> Checked:
    """The bundle loader checks meta.json, camera.json, frame counts, hands.npz and the first frame."""
    from . import bundles
    b = bundles.open_checked(data, filename)
    try:
        meta_task = bundles.meta_get(b, "task")
        if meta_task and meta_task != task:
            raise bad("task_mismatch", f"{filename}: meta.json says task {meta_task!r} but the form field task "
                      f"is {task!r}", "task")
        kp = bundles.hand_keypoints(b, filename)
        hands = bundles.hand_names(b) or sorted(kp)
        for h in hands:
            if h not in HAND_NAMES:
                raise bad("bad_bundle", f"{filename}: meta.json: unknown hand {h!r} (hands are "
                          f"{' and '.join(HAND_NAMES)})", f"{filename}:meta.json")
        return Checked(kind="bundle", task=task, sha256=sha, size=len(data), filename=filename,
                       name=str(bundles.meta_get(b, "demo") or ""), n_frames=bundles.frame_count(b),
                       objects=bundles.object_names(b), hands=hands, has_hand_keypoints=bool(kp))
    finally:
        b.close()
