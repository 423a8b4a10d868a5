"""The review page's frame cache (:mod:`annotate.review_frames`): the compact store's memory
cap, disk spill and cleanup, the keyframe index, the key and delta blobs, and frames served
before and after the store holds them having the pixels of a direct decode."""

from __future__ import annotations

import time
from fractions import Fraction

import av
import numpy as np
import pytest

from annotate.floorview import view_bgr
from annotate.review_frames import (
    Crop,
    FrameCache,
    FramePacker,
    FrameStore,
    floor_crop,
    inflate,
)
from annotate.review_seek import SeekingDecoder, keyframe_indices
from annotate.review_views import ViewCache, encode_view
from hitme.video import PixelFormat, read_frame_times, read_frames

N_FRAMES, GOP, W, H = 36, 8, 96, 64


@pytest.fixture(scope="module")
def gop_video(tmp_path_factory):
    """A 96x64 H.264 clip of 36 textured frames, a keyframe every 8 (a long-GOP seek)."""
    path = tmp_path_factory.mktemp("frames") / "clip.mp4"
    rng = np.random.default_rng(3)
    base = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    with av.open(str(path), "w", format="mp4") as out:
        s = out.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = W, H, "yuv420p"
        s.codec_context.gop_size = GOP
        s.options = {"crf": "18", "bf": "0", "sc_threshold": "0", "keyint_min": str(GOP)}
        for k in range(N_FRAMES):
            img = np.roll(base, 2 * k, axis=1)
            frame = av.VideoFrame.from_ndarray(img, format="bgr24")
            frame.pts, frame.time_base = k, Fraction(1, 30)
            out.mux(s.encode(frame))
        out.mux(s.encode(None))
    return path


@pytest.fixture(scope="module")
def direct(gop_video):
    return {f.index: f for f in read_frames(gop_video, PixelFormat.YUV420P)}


def _maps_inside(crop: Crop) -> tuple[np.ndarray, np.ndarray]:
    """A 20x20 view's remap tables sampling well inside ``crop`` (fractional pixels)."""
    u = np.linspace(crop.x0 + 3.3, crop.x1 - 4.6, 20, dtype=np.float32)
    v = np.linspace(crop.y0 + 3.1, crop.y1 - 4.2, 20, dtype=np.float32)
    mu, mv = np.meshgrid(u, v)
    return mu.astype(np.float32), mv.astype(np.float32)


def _view(frame, maps) -> bytes:
    return encode_view(view_bgr(frame.y, frame.cb, frame.cr, maps))


def test_store_keeps_the_cap_spills_least_recent_to_disk_and_removes_it(tmp_path):
    store = FrameStore(memory_bytes=250, disk_bytes=350, folder=tmp_path)
    blobs = {k: bytes([k]) * 100 for k in range(8)}
    for k in range(2):
        store.put(k, blobs[k])
    assert store.in_memory == 200 and store.folder is None  # under the cap: nothing on disk
    assert store.get(0) == blobs[0]  # 0 is now the most recently used
    for k in range(2, 8):
        store.put(k, blobs[k])
    assert store.in_memory <= 250 and store.on_disk <= 350
    files = sorted(p.name for p in store.folder.iterdir())
    # Spilled least recently used first (1, then 0 which was read, 2), past 350 B dropped.
    assert files == ["0000000.z", "0000001.z", "0000002.z"] and store.dropped == 3
    kept = [k for k in range(8) if k in store]
    assert kept == [0, 1, 2, 6, 7] and all(store.get(k) == blobs[k] for k in kept)
    assert store.get(4) is None and len(store) == 5
    folder = store.folder
    store.close()
    assert not folder.exists() and len(store) == 0 and store.get(0) is None
    store.put(9, bytes(1000))  # a late put from a pass being stopped keeps nothing
    assert len(store) == 0 and store.folder is None


def test_keyframe_index_and_seeking_decoder(gop_video, direct):
    times = read_frame_times(gop_video)
    kf = keyframe_indices(gop_video, times)
    assert kf.tolist() == list(range(0, N_FRAMES, GOP))
    dec = SeekingDecoder(gop_video, times, kf)
    seen: list[int] = []
    f = dec.frame_at(21, lambda fr: seen.append(fr.index))
    assert seen == list(range(16, 22))  # from the keyframe before it, not from the start
    np.testing.assert_array_equal(f.pixels, direct[21].pixels)
    seen.clear()
    dec.frame_at(23, lambda fr: seen.append(fr.index))
    assert seen == [22, 23]  # a little ahead: decoded on
    seen.clear()
    np.testing.assert_array_equal(dec.frame_at(5, seen.append).pixels, direct[5].pixels)
    assert [fr.index for fr in seen] == list(range(0, 6))
    dec.close()


def test_crop_packs_losslessly_and_knows_what_a_view_can_reach():
    crop = floor_crop(np.array([[10.2, 7.9], [61.5, 40.1]]), W, H, margin_px=3)
    assert (crop.x0, crop.y0, crop.x1, crop.y1) == (6, 4, 66, 44)
    assert floor_crop(np.full((2, 2), np.nan), W, H) == Crop.whole(W, H)
    assert crop.covers(_maps_inside(crop))
    mu, mv = _maps_inside(crop)
    assert not crop.covers((mu - 4.0, mv))  # its bilinear neighbours leave the rectangle
    assert not crop.covers((mu, mv + np.float32(np.nan)))
    assert Crop.whole(W, H).covers((mu - 500.0, mv))  # replicated borders: whole frame


def test_frames_before_and_after_they_are_stored_have_the_pixels_of_a_direct_decode(
        gop_video, direct, tmp_path):
    times = read_frame_times(gop_video)
    crop = Crop(16, 8, 80, 56, W, H)
    maps = _maps_inside(crop)
    store = FrameStore(memory_bytes=3 * 6000, folder=tmp_path)  # a few frames in memory
    cache = FrameCache(gop_video, times, crop, store, recent=2, fill_ahead=4)
    before = {k: _view(cache.get(k), maps) for k in (29, 30, 3, 17)}  # on demand, seeking
    np.testing.assert_array_equal(cache.get(30).pixels, direct[30].pixels)
    # The pass (annotate.review_scan) packs every frame in order (this clip scrolls 2 px a
    # frame: every block changes; allowed here, so that deltas of deltas' keys are tested).
    packer = FramePacker(crop, max_changed=1.0)
    for k in range(N_FRAMES):
        store.put(k, packer.pack(direct[k]))
    assert cache.stored == N_FRAMES
    assert store.on_disk > 0 and store.in_memory <= store.memory_bytes
    kinds = [store.get(k)[:1] for k in range(N_FRAMES)]
    assert kinds[0] == b"K" and kinds.count(b"D") > N_FRAMES // 2
    for k in range(N_FRAMES):
        got = cache.get(k)
        want = direct[k]
        for plane, sl in (("y", np.s_[8:56, 16:80]), ("cb", np.s_[4:28, 8:40]),
                          ("cr", np.s_[4:28, 8:40])):
            np.testing.assert_array_equal(getattr(got, plane)[sl], getattr(want, plane)[sl])
        assert _view(got, maps) == _view(want, maps)
        if k in before:
            assert before[k] == _view(want, maps)
    # The store's frames are the crop only; ``whole`` decodes the frame itself.
    assert cache.get(12).y[0, 0] == 0
    np.testing.assert_array_equal(cache.get(12, whole=True).pixels, direct[12].pixels)
    folder = store.folder
    cache.close()
    assert not folder.exists()
    with pytest.raises(IndexError):
        cache.get(N_FRAMES)


def test_packer_makes_a_key_frame_when_a_difference_is_large_and_inflates_exactly(direct):
    crop = Crop.whole(W, H)
    packer = FramePacker(crop, max_changed=0.25)
    f0 = direct[0]
    y = f0.y.copy()
    y[5, 7] ^= 0xFF  # one byte: one block of 144 differs
    still = type(f0).from_planes(1, 0.1, y, f0.cb, f0.cr)
    blobs = [packer.pack(f0), packer.pack(still), packer.pack(direct[1])]  # 2 px scroll: key
    assert [b[:1] for b in blobs] == [b"K", b"D", b"K"]
    assert int.from_bytes(blobs[1][1:5], "little") == 0  # the key frame it differs from
    assert len(blobs[1]) == 5 + 144 // 8 + 64  # header, mask, the one block
    keys = {0: inflate(blobs[0], {}.get)}
    np.testing.assert_array_equal(crop.frame(inflate(blobs[1], keys.get), 1, 0.1).pixels,
                                  still.pixels)
    assert inflate(blobs[1], {}.get) is None  # its key frame not kept: not kept either
    np.testing.assert_array_equal(inflate(blobs[2], {}.get), crop.raw(direct[1]))


def test_a_request_the_store_cannot_answer_fills_the_frames_after_it(gop_video, direct):
    times = read_frame_times(gop_video)
    cache = FrameCache(gop_video, times, Crop.whole(W, H), recent=3, fill_ahead=6)
    cache.start()
    cache.get(20)
    deadline = time.monotonic() + 20
    while 26 not in cache.store and time.monotonic() < deadline:
        time.sleep(0.02)
    # The frames decoded on the way that were still held (18-20), then the next six.
    assert [k for k in range(N_FRAMES) if k in cache.store] == list(range(18, 27))
    np.testing.assert_array_equal(
        cache.crop.frame(inflate(cache.store.get(24), {}.get), 24, times[24]).pixels,
        direct[24].pixels)
    cache.close()


def test_view_cache_drops_the_least_recent_past_its_byte_cap():
    vc = ViewCache(max_bytes=250)
    for k in range(4):
        vc.put("a", k, bytes(100))
    assert len(vc) == 2 and vc.bytes == 200
    assert vc.get("a", 0) is None and vc.get("a", 3) == bytes(100)
