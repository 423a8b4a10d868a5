"""Any frame of the overhead video, fast, for the review page: the frame cache.

A view of a bounce (:mod:`annotate.review_views`) is resampled from one decoded frame. A
decoder already at the frame costs a few milliseconds, but reaching a frame far from the
decoder on long-GOP H.264 decodes every frame from the keyframe before it (a second for a
250-frame GOP at 1080p). Raw frames cannot all be kept (20 minutes of 1080p30 is 110 GB of
YUV planes), so the review's one decode of the video (:mod:`annotate.review_scan`) keeps a
compact, lossless copy of the part of every frame the views can see:

- :class:`Crop`: the rectangle of the image the floor's views can reach (the grid square,
  widened by a view's half side, on the views' plane), its three YUV planes;
- :class:`FramePacker`: each frame's rectangle as a blob, either deflated whole (a key frame)
  or as only the blocks of it that differ from the last key frame (a fixed camera's codec
  leaves most of the floor unchanged): lossless, so a view made from the stored copy has
  exactly the pixels of one made from a direct decode; :func:`inflate` undoes it;
- :class:`FrameStore`: those blobs in memory up to a byte cap, the least recently used
  spilled to files in a temporary folder beyond it (up to a disk cap; past both, a frame is
  not kept and is decoded again when asked), the folder removed by :meth:`FrameStore.close`;
- :class:`SeekingDecoder`: the on-demand decoder for frames the store cannot answer (past its
  caps, or a whole frame for a view off the rectangle), positioned by a keyframe index (read
  from the packets, nothing decoded): it decodes on when the frame is a little ahead of it and
  otherwise seeks to the keyframe at or before the frame;
- :class:`FrameCache`: a frame by index, from the store (one inflate and paste) or else the
  on-demand decoder, whose fill thread then stores the frames around it (the ones decoded on
  the way and the next :attr:`FrameCache.fill_ahead`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
import weakref
import zlib
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from annotate.review_seek import SeekingDecoder, keyframe_indices
from hitme.errors import VideoError
from hitme.video import Frame, PixelFormat

ZLIB_LEVEL = 1
"""Deflate's fastest level: a stored 1080p frame's floor is ~0.4 MB (of 1.8 MB raw)."""


@dataclass(frozen=True)
class Crop:
    """The image rectangle ``[x0, x1) x [y0, y1)`` (even bounds) of a ``width x height`` frame
    that is stored; the chroma planes' rectangle is half of it.

    Examples
    --------
    >>> c = Crop(2, 0, 6, 4, 8, 4)
    >>> f = Frame.from_planes(0, 0.0, np.arange(32, dtype=np.uint8).reshape(4, 8),
    ...                       np.full((2, 4), 7, np.uint8), np.full((2, 4), 9, np.uint8))
    >>> c.raw_size, c.raw(f)[:4].tolist()
    (24, [2, 3, 4, 5])
    >>> g = c.frame(c.raw(f), 0, 0.0)
    >>> g.y[:, 2:6].tolist() == f.y[:, 2:6].tolist(), int(g.y[0, 0]), int(g.cr[1, 2])
    (True, 0, 9)
    """

    x0: int
    y0: int
    x1: int
    y1: int
    width: int
    height: int

    @classmethod
    def whole(cls, width: int, height: int) -> Crop:
        return cls(0, 0, width, height, width, height)

    @property
    def raw_size(self) -> int:
        """Bytes of the rectangle's three planes."""
        w, h = self.x1 - self.x0, self.y1 - self.y0
        return w * h + 2 * (w // 2) * (h // 2)

    def raw(self, frame: Frame) -> NDArray[np.uint8]:
        """The rectangle of ``frame``'s planes (Y, then Cb, then Cr), one flat copy."""
        x0, y0, x1, y1 = self.x0, self.y0, self.x1, self.y1
        w, h = x1 - x0, y1 - y0
        q = (w // 2) * (h // 2)
        out = np.empty(self.raw_size, np.uint8)
        out[:w * h].reshape(h, w)[...] = frame.y[y0:y1, x0:x1]
        cy, cx = slice(y0 // 2, y1 // 2), slice(x0 // 2, x1 // 2)
        out[w * h:w * h + q].reshape(h // 2, w // 2)[...] = frame.cb[cy, cx]
        out[w * h + q:].reshape(h // 2, w // 2)[...] = frame.cr[cy, cx]
        return out

    def frame(self, raw: NDArray[np.uint8], index: int, t_s: float) -> Frame:
        """A full-size frame with the rectangle's planes ``raw`` (:meth:`raw`) in place and
        zeros elsewhere (no view reads there)."""
        w, h = self.x1 - self.x0, self.y1 - self.y0
        pixels = np.zeros((self.height * 3 // 2, self.width), np.uint8)
        out = Frame(index, t_s, pixels, PixelFormat.YUV420P)
        out.y[self.y0:self.y1, self.x0:self.x1] = raw[:w * h].reshape(h, w)
        q = (w // 2) * (h // 2)
        cy, cx = slice(self.y0 // 2, self.y1 // 2), slice(self.x0 // 2, self.x1 // 2)
        out.cb[cy, cx] = raw[w * h:w * h + q].reshape(h // 2, w // 2)
        out.cr[cy, cx] = raw[w * h + q:].reshape(h // 2, w // 2)
        return out

    def covers(self, maps: tuple[NDArray[np.float32], NDArray[np.float32]]) -> bool:
        """Whether every pixel a view with these remap ``maps`` (luma pixel coordinates)
        samples, luma and chroma, bilinear neighbours and replicated borders included, is in
        the rectangle (:func:`annotate.floorview.view_bgr`)."""
        mu, mv = (np.asarray(m, dtype=np.float64) for m in maps)
        if not (np.isfinite(mu).all() and np.isfinite(mv).all()):
            return False

        def inside(lo: float, hi: float, c0: int, c1: int, size: int) -> bool:
            a = min(max(int(np.floor(lo)) - 1, 0), size - 1)
            b = min(max(int(np.ceil(hi)) + 1, 0), size - 1)
            return c0 <= a and b < c1

        cx, cy = (mu - 0.5) / 2.0, (mv - 0.5) / 2.0
        return (inside(mu.min(), mu.max(), self.x0, self.x1, self.width)
                and inside(mv.min(), mv.max(), self.y0, self.y1, self.height)
                and inside(cx.min(), cx.max(), self.x0 // 2, self.x1 // 2, self.width // 2)
                and inside(cy.min(), cy.max(), self.y0 // 2, self.y1 // 2, self.height // 2))


def floor_crop(pixels_uv: NDArray[np.float64], width: int, height: int,
               margin_px: int = 4) -> Crop:
    """The even-bounded rectangle around image points ``pixels_uv`` (n, 2), widened by
    ``margin_px`` and clipped to the frame (the whole frame when none is finite)."""
    uv = np.asarray(pixels_uv, dtype=float).reshape(-1, 2)
    uv = uv[np.isfinite(uv).all(axis=1)]
    if not len(uv):
        return Crop.whole(width, height)
    x0 = int(np.clip(np.floor(uv[:, 0].min()) - margin_px, 0, width)) // 2 * 2
    y0 = int(np.clip(np.floor(uv[:, 1].min()) - margin_px, 0, height)) // 2 * 2
    x1 = min(-(-int(np.clip(np.ceil(uv[:, 0].max()) + margin_px, 0, width)) // 2) * 2, width)
    y1 = min(-(-int(np.clip(np.ceil(uv[:, 1].max()) + margin_px, 0, height)) // 2) * 2, height)
    if x1 <= x0 or y1 <= y0:
        return Crop.whole(width, height)
    return Crop(x0, y0, x1, y1, width, height)


_KEY, _DELTA = b"K", b"D"

BLOCK = 64
"""Bytes of the rectangle's planes compared (and kept) together in a delta blob."""


class FramePacker:
    """Frames of one :class:`Crop`, in decode order, as the store's compact blobs.

    A *key* blob is the rectangle's planes deflated (zlib's fastest level). A *delta* blob
    names the last key frame packed and keeps only the :data:`BLOCK`-byte blocks of the planes
    that differ from it, as they are (a bit mask of which, then those blocks, then the few
    bytes past the last whole block). A fixed camera's codec copies most of the floor
    unchanged from frame to frame within a group of pictures, so most blocks are the key
    frame's: on the 1080p hd clip a delta is ~0.15 MB of the 2 MB rectangle, made in a third
    of the time deflating the frame takes (``benchmarks/bench_review_serve.py``). Lossless
    either way. A frame with more than ``max_changed`` of its blocks changed (a new keyframe
    of the video, a change of light) is packed as a key and becomes the reference. Not
    thread-safe (the pass packs in order); :func:`inflate` is the inverse.

    Examples
    --------
    >>> p = FramePacker(Crop.whole(32, 16))
    >>> f0 = Frame.from_planes(0, 0.0, np.full((16, 32), 9, np.uint8),
    ...                        np.full((8, 16), 5, np.uint8), np.full((8, 16), 6, np.uint8))
    >>> y = f0.y.copy()
    >>> y[0, 0] = 250  # one block of 12 changed
    >>> b0, b1 = p.pack(f0), p.pack(Frame.from_planes(1, 0.1, y, f0.cb, f0.cr))
    >>> b0[:1], b1[:1], len(b1), inflate(b1, {0: inflate(b0, {}.get)}.get)[:3].tolist()
    (b'K', b'D', 71, [250, 9, 9])
    """

    def __init__(self, crop: Crop, max_changed: float = 0.2, level: int = ZLIB_LEVEL) -> None:
        self.crop = crop
        self.max_changed = max_changed
        self.level = level
        self._key: tuple[int, NDArray[np.uint8]] | None = None

    def pack(self, frame: Frame, key: bool = False) -> bytes:
        """``frame``'s blob (``key``: a key blob whatever the difference)."""
        raw = self.crop.raw(frame)
        if not key and self._key is not None:
            full = raw.size - raw.size % BLOCK
            # Compared 8 bytes at a time (a block is 8 words).
            words = raw[:full].view(np.uint64).reshape(-1, BLOCK // 8)
            changed = (words != self._key[1][:full].view(np.uint64).reshape(words.shape)
                       ).any(axis=1)
            if changed.mean() <= self.max_changed:
                return b"".join((_DELTA, self._key[0].to_bytes(4, "little"),
                                 np.packbits(changed).tobytes(),
                                 raw[:full].reshape(-1, BLOCK)[changed].tobytes(),
                                 raw[full:].tobytes()))
        self._key = (frame.index, raw)
        return _KEY + zlib.compress(raw, self.level)


def inflate(blob: bytes, key_raw: Callable[[int], NDArray[np.uint8] | None]
            ) -> NDArray[np.uint8] | None:
    """The rectangle's planes (:meth:`Crop.raw`) a :class:`FramePacker` blob holds;
    ``key_raw(index)`` gives a key frame's (None: not kept, and so neither is this frame)."""
    data = memoryview(blob)
    if data[:1] == _KEY:
        return np.frombuffer(zlib.decompress(data[1:]), np.uint8)
    ref = key_raw(int.from_bytes(data[1:5], "little"))
    if ref is None:
        return None
    full = ref.size - ref.size % BLOCK
    blocks = full // BLOCK
    at = 5 + (blocks + 7) // 8
    changed = np.unpackbits(np.frombuffer(data[5:at], np.uint8), count=blocks).astype(bool)
    end = at + int(changed.sum()) * BLOCK
    out = ref.copy()
    out[:full].reshape(-1, BLOCK)[changed] = np.frombuffer(data[at:end], np.uint8).reshape(
        -1, BLOCK)
    out[full:] = np.frombuffer(data[end:], np.uint8)
    return out


class FrameStore:
    """Compact frames by index: in memory up to ``memory_bytes``, spilled (least recently
    used first) to files in a temporary folder up to ``disk_bytes``; thread-safe.

    The folder (made on the first spill, under ``folder`` or the system's temporary folder)
    is removed by :meth:`close`, or when the store is garbage-collected or the process exits.
    """

    def __init__(self, memory_bytes: int = 512 << 20, disk_bytes: int = 16 << 30,
                 folder: str | os.PathLike | None = None) -> None:
        self.memory_bytes = int(memory_bytes)
        self.disk_bytes = int(disk_bytes)
        self._parent = folder
        self._mem: OrderedDict[int, bytes] = OrderedDict()
        self._disk: dict[int, int] = {}  # index -> size of its file
        self.in_memory = 0
        self.on_disk = 0
        self.dropped = 0
        self.folder: Path | None = None
        self._cleanup: weakref.finalize | None = None
        self._closed = False
        self._lock = threading.Lock()

    def __contains__(self, index: int) -> bool:
        with self._lock:
            return index in self._mem or index in self._disk

    def __len__(self) -> int:
        with self._lock:
            return len(self._mem) + len(self._disk)

    def put(self, index: int, blob: bytes) -> None:
        with self._lock:
            if self._closed or index in self._mem or index in self._disk:
                return
            self._mem[index] = blob
            self.in_memory += len(blob)
            while self.in_memory > self.memory_bytes and self._mem:
                old, data = self._mem.popitem(last=False)
                self.in_memory -= len(data)
                self._spill(old, data)

    def get(self, index: int) -> bytes | None:
        with self._lock:
            blob = self._mem.get(index)
            if blob is not None:
                self._mem.move_to_end(index)
                return blob
            if index not in self._disk:
                return None
            return self._file(index).read_bytes()

    def _spill(self, index: int, blob: bytes) -> None:
        if self.on_disk + len(blob) > self.disk_bytes:
            self.dropped += 1
            return
        if self.folder is None:
            self.folder = Path(tempfile.mkdtemp(prefix="hitme-review-frames-", dir=self._parent))
            self._cleanup = weakref.finalize(self, shutil.rmtree, str(self.folder), True)
        self._file(index).write_bytes(blob)
        self._disk[index] = len(blob)
        self.on_disk += len(blob)

    def _file(self, index: int) -> Path:
        return self.folder / f"{index:07d}.z"

    def close(self) -> None:
        """Forget every frame and remove the folder (a store closed keeps nothing more)."""
        with self._lock:
            self._closed = True
            self._mem.clear()
            self._disk.clear()
            self.in_memory = self.on_disk = 0
            if self._cleanup is not None:
                self._cleanup()
            self.folder, self._cleanup = None, None


class FrameCache:
    """Every frame of one video by index, for the review page (see the module notes).

    Parameters
    ----------
    path : path-like
    frame_times_s : array_like, shape (n,)
        Every frame's presentation time.
    crop : Crop
        The part of each frame stored (:func:`floor_crop`); the frames :meth:`get` returns
        hold only it (zeros elsewhere) when they come from the store.
    store : FrameStore, optional
        The compact frames (:class:`FramePacker` blobs), filled by the caller's pass
        (:mod:`annotate.review_scan`; default: an empty store with 512 MB in memory, 16 GB
        on disk).
    recent : int
        Whole frames kept as the on-demand decoder decoded them (a 1080p frame is 3 MB).
    fill_ahead : int
        Frames stored ahead of a requested frame that was not stored.
    """

    def __init__(self, path: str | os.PathLike, frame_times_s: Sequence[float], crop: Crop,
                 store: FrameStore | None = None, recent: int = 32,
                 fill_ahead: int = 60) -> None:
        self.path = str(path)
        self.times = np.asarray(frame_times_s, dtype=float)
        self.crop = crop
        self.store = store if store is not None else FrameStore()
        self.recent = recent
        self.fill_ahead = fill_ahead
        self._recent: OrderedDict[int, Frame] = OrderedDict()
        self._recent_lock = threading.Lock()
        self._keys: OrderedDict[int, NDArray[np.uint8]] = OrderedDict()  # key frames inflated
        self._decoder: SeekingDecoder | None = None
        self._decoder_lock = threading.Lock()
        self._fill_packer = FramePacker(crop)
        self._stop = threading.Event()
        self._hinted = threading.Event()
        self._hint = -1
        self._threads: list[threading.Thread] = []

    def get(self, index: int, whole: bool = False) -> Frame:
        """Frame ``index`` (0-based, as :attr:`times`); ``whole``: all of it, not only the
        stored :attr:`crop` (never from the store then).

        Raises
        ------
        IndexError
            An index outside the video.
        VideoError
            The video cannot be decoded there.
        """
        if not 0 <= index < len(self.times):
            raise IndexError(f"frame {index} is outside the video (0..{len(self.times) - 1})")
        with self._recent_lock:
            if index in self._recent:
                self._recent.move_to_end(index)
                return self._recent[index]
        blob = None if whole else self.store.get(index)
        raw = None if blob is None else inflate(blob, self._key_raw)
        if raw is not None:  # (not kept among the recent: those are whole frames)
            return self.crop.frame(raw, index, float(self.times[index]))
        with self._decoder_lock:
            if self._decoder is None:
                self._decoder = SeekingDecoder(self.path, self.times,
                                               keyframe_indices(self.path, self.times),
                                               keep_before=self.recent)
            frame = self._decoder.frame_at(index, self._remember)
        self._hint = index
        self._hinted.set()
        return frame

    def _key_raw(self, index: int, kept: int = 4) -> NDArray[np.uint8] | None:
        """Key frame ``index``'s planes, the last ``kept`` used held inflated."""
        with self._recent_lock:
            if index in self._keys:
                self._keys.move_to_end(index)
                return self._keys[index]
        blob = self.store.get(index)
        if blob is None or blob[:1] != _KEY:
            return None
        raw = inflate(blob, self._key_raw)
        with self._recent_lock:
            self._keys[index] = raw
            while len(self._keys) > kept:
                self._keys.popitem(last=False)
        return raw

    def _remember(self, frame: Frame) -> None:
        with self._recent_lock:
            self._recent[frame.index] = frame
            self._recent.move_to_end(frame.index)
            while len(self._recent) > self.recent:
                self._recent.popitem(last=False)

    def _keep(self, frame: Frame) -> None:
        if frame.index not in self.store:
            self.store.put(frame.index, self._fill_packer.pack(frame, key=True))

    @property
    def stored(self) -> int:
        """How many frames the store holds."""
        return len(self.store)

    def start(self) -> None:
        """Start the fill thread (frames the store could not answer, and those after them)."""
        self._threads = [threading.Thread(target=self._fill, name="frames-fill", daemon=True)]
        for t in self._threads:
            t.start()

    def _fill(self) -> None:
        """After a request the store could not answer: store the frames decoded on the way,
        then the next :attr:`fill_ahead` from the decoder's position."""
        while not self._stop.is_set():
            if not self._hinted.wait(0.5):
                continue
            self._hinted.clear()
            k = self._hint
            with self._recent_lock:
                decoded = list(self._recent.values())
            for frame in decoded:
                self._keep(frame)
            for _ in range(self.fill_ahead):
                if self._stop.is_set() or self._hinted.is_set():
                    break
                with self._decoder_lock:
                    d = self._decoder
                    if d is None or not k <= d.pos < k + self.fill_ahead \
                            or d.pos + 1 in self.store:
                        break
                    try:
                        frame = d.next_frame()
                    except VideoError:
                        break
                if frame is None:
                    break
                self._keep(frame)

    def close(self) -> None:
        """Stop the background work, close the decoder, remove the stored frames."""
        self._stop.set()
        for t in self._threads:
            t.join(10)
        with self._decoder_lock:
            if self._decoder is not None:
                self._decoder.close()
        self.store.close()


__all__ = ["BLOCK", "Crop", "FrameCache", "FramePacker", "FrameStore", "floor_crop", "inflate"]
