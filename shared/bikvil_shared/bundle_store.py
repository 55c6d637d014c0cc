"""Where a demo bundle's files live: a directory or a zip (path or bytes), read safely.

Zip safety: member names must be relative paths without ``..`` (no zip-slip), the member count, the total
uncompressed size, each member's size and its compression ratio are capped (no decompression bombs), and a
member is never read past its declared size. Nothing is ever extracted to disk.
"""
from __future__ import annotations

import io
import os
import posixpath
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path


class BundleError(ValueError):
    """A demo bundle that cannot be used; the message names the bundle, the file inside it and the problem."""


@dataclass(frozen=True)
class BundleLimits:
    """Caps that protect the loader from hostile or broken uploads (all documented in docs/bundle.md)."""

    max_members: int = 200_000                 #: most files a zip bundle may hold
    max_total_bytes: int = 16 * 1024**3        #: most uncompressed bytes over all members of a zip (16 GiB)
    max_member_bytes: int = 4 * 1024**3        #: most uncompressed bytes of one member (4 GiB)
    max_ratio: float = 200.0                   #: most uncompressed/compressed size ratio of one member
    ratio_min_bytes: int = 1024**2             #: the ratio cap applies to members larger than this (1 MiB)
    max_frames: int = 100_000                  #: most frames a bundle may have
    max_objects: int = 255                     #: most objects (8-bit masks)


def _check_member_name(name: str) -> str | None:
    """The problem with a zip member name, or None when it is a safe relative path."""
    if "\\" in name or "\x00" in name:
        return "contains a backslash or NUL"
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return "is an absolute path"
    parts = name.split("/")
    if any(p == ".." for p in parts):
        return "climbs out of the bundle ('..')"
    return None


class Store:
    """Read-only access to the files of a bundle by their relative posix names."""

    label: str

    def names(self) -> list[str]:
        raise NotImplementedError

    def size(self, name: str) -> int:
        raise NotImplementedError

    def read(self, name: str) -> bytes:
        raise NotImplementedError

    def exists(self, name: str) -> bool:
        return name in self._name_set()

    def _name_set(self) -> set[str]:
        if not hasattr(self, "_names_cache"):
            self._names_cache = set(self.names())
        return self._names_cache

    def media(self, name: str):
        """Something PyAV can open repeatedly: a file path (directories) or a zero-argument factory of files."""
        data = self.read(name)
        return lambda: io.BytesIO(data)

    def listdir(self, folder: str) -> list[str]:
        """Names of the files directly inside ``folder`` (relative names, e.g. ``rgb/000000.png``), sorted."""
        prefix = folder.rstrip("/") + "/"
        return sorted(n for n in self._name_set() if n.startswith(prefix) and "/" not in n[len(prefix):])

    def close(self) -> None:
        pass


class DirStore(Store):
    """A bundle unpacked into a directory; files that resolve outside it (symlinks) are refused."""

    def __init__(self, root: Path, limits: BundleLimits):
        self.root = root.resolve()
        self.label = str(root)
        self.limits = limits

    def names(self) -> list[str]:
        out = []
        for dirpath, _dirs, files in os.walk(self.root):
            rel = os.path.relpath(dirpath, self.root)
            for f in files:
                out.append(f if rel == "." else posixpath.join(*Path(rel).parts, f))
                if len(out) > self.limits.max_frames * 4 + 100:
                    raise BundleError(f"{self.label}: more than {len(out)} files in the bundle directory")
        return out

    def _path(self, name: str) -> Path:
        p = (self.root / name).resolve()
        if self.root not in p.parents:
            raise BundleError(f"{self.label}: {name}: resolves outside the bundle directory")
        return p

    def size(self, name: str) -> int:
        return self._path(name).stat().st_size

    def media(self, name: str):
        p = self._path(name)
        if not p.is_file():
            raise BundleError(f"{self.label}: {name}: missing")
        return lambda: str(p)

    def read(self, name: str) -> bytes:
        p = self._path(name)
        if not p.is_file():
            raise BundleError(f"{self.label}: {name}: missing")
        if p.stat().st_size > self.limits.max_member_bytes:
            raise BundleError(f"{self.label}: {name}: larger than max_member_bytes={self.limits.max_member_bytes}")
        return p.read_bytes()


class ZipStore(Store):
    """A zip bundle; meta.json may sit at the root or inside one top-level folder."""

    def __init__(self, source: Path | bytes, limits: BundleLimits):
        self.limits = limits
        self.label = str(source) if isinstance(source, Path) else "<uploaded zip>"
        try:
            self.zf = zipfile.ZipFile(source if isinstance(source, Path) else io.BytesIO(source))
        except (zipfile.BadZipFile, OSError, ValueError) as e:
            raise BundleError(f"{self.label}: not a readable zip file ({e})") from None
        infos = self.zf.infolist()
        if len(infos) > limits.max_members:
            raise BundleError(f"{self.label}: {len(infos)} members, more than max_members={limits.max_members}")
        total = 0
        self._infos: dict[str, zipfile.ZipInfo] = {}
        for info in infos:
            problem = _check_member_name(info.filename)
            if problem:
                raise BundleError(f"{self.label}: member {info.filename!r} {problem}; refusing the bundle")
            if info.is_dir():
                continue
            if info.filename in self._infos:
                raise BundleError(f"{self.label}: member {info.filename!r} appears twice; refusing the bundle")
            if info.file_size > limits.max_member_bytes:
                raise BundleError(f"{self.label}: {info.filename}: uncompressed size {info.file_size} B exceeds "
                                  f"max_member_bytes={limits.max_member_bytes}")
            if info.file_size > limits.ratio_min_bytes and \
                    info.file_size > limits.max_ratio * max(info.compress_size, 1):
                raise BundleError(f"{self.label}: {info.filename}: compression ratio "
                                  f"{info.file_size / max(info.compress_size, 1):.0f} exceeds max_ratio="
                                  f"{limits.max_ratio:g} (decompression bomb?)")
            total += info.file_size
            self._infos[info.filename] = info
        if total > limits.max_total_bytes:
            raise BundleError(f"{self.label}: total uncompressed size {total} B exceeds "
                              f"max_total_bytes={limits.max_total_bytes} (decompression bomb?)")
        self.prefix = ""
        if "meta.json" not in self._infos:
            tops = {n.split("/", 1)[0] for n in self._infos if "/" in n}
            metas = [n for n in self._infos if n.count("/") == 1 and n.endswith("/meta.json")]
            if len(metas) == 1 and len(tops) == 1:
                self.prefix = metas[0][: -len("meta.json")]

    def names(self) -> list[str]:
        n = len(self.prefix)
        return [k[n:] for k in self._infos if k.startswith(self.prefix)]

    def size(self, name: str) -> int:
        return self._infos[self.prefix + name].file_size

    def read(self, name: str) -> bytes:
        info = self._infos.get(self.prefix + name)
        if info is None:
            raise BundleError(f"{self.label}: {name}: missing")
        try:
            with self.zf.open(info) as f:
                data = f.read(info.file_size + 1)
        except (zipfile.BadZipFile, zlib.error, OSError, ValueError, EOFError, RuntimeError, NotImplementedError) as e:
            # RuntimeError: encrypted member; NotImplementedError: unsupported compression method; zlib: corrupt data
            raise BundleError(f"{self.label}: {name}: cannot be read from the zip ({e})") from None
        if len(data) > info.file_size:
            raise BundleError(f"{self.label}: {name}: holds more data than its declared size")
        return data

    def close(self) -> None:
        self.zf.close()


def open_store(source: str | os.PathLike | bytes | bytearray, limits: BundleLimits) -> Store:
    """A directory, a zip file path, or zip bytes."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        return ZipStore(bytes(source), limits)
    path = Path(source)
    if path.is_dir():
        return DirStore(path, limits)
    if not path.exists():
        raise BundleError(f"{path}: no such bundle (expected a directory or a .zip file)")
    return ZipStore(path, limits)
