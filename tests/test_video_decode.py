"""H.264 decoding of the real PaVE captures (../shared/fixtures/real)."""

from __future__ import annotations

import io
import random
from dataclasses import replace
from pathlib import Path

import av
import numpy as np
import pytest

from ardrone_autoland.h264 import H264Decoder
from ardrone_autoland.protocol.pave import FrameType, PaveFrame, PaveFramer


def load(fixtures_dir: Path, name: str) -> list[PaveFrame]:
    return PaveFramer().feed((fixtures_dir / "real" / name).read_bytes())


def decode_all(decoder: H264Decoder, frames: list[PaveFrame]) -> list[list[np.ndarray]]:
    return [decoder.decode(f) for f in frames]


def with_payload(frame: PaveFrame, payload: bytes) -> PaveFrame:
    return replace(frame, payload=payload, payload_size=len(payload))


def reference_decode(frames: list[PaveFrame]) -> list[np.ndarray]:
    """Decode the raw Annex-B stream with PyAV's demuxer: a path that shares no code with
    H264Decoder's per-packet decoding, cropping or counters."""
    stream = b"".join(f.payload for f in frames)
    with av.open(io.BytesIO(stream), mode="r", format="h264") as container:
        return [f.to_ndarray(format="bgr24") for f in container.decode(video=0)]


def test_pave_bin_decodes_17_images_after_the_first_idr(fixtures_dir: Path) -> None:
    frames = load(fixtures_dir, "pave.bin")
    decoder = H264Decoder()
    results = decode_all(decoder, frames)
    # frames 0..2 precede the first IDR (index 3): skipped quietly, not errors
    assert [len(r) for r in results] == [0, 0, 0] + [1] * 17
    images = [im for r in results for im in r]
    assert len(images) == 17
    for image in images:
        assert image.shape == (360, 640, 3)
        assert image.dtype == np.uint8
        assert image.flags["C_CONTIGUOUS"]
        assert image.std() > 10  # a real picture, not a flat concealment frame
    assert (decoder.decoded, decoder.skipped, decoder.errors) == (17, 3, 0)
    # consecutive frames of a moving camera differ, but not completely
    diff = np.abs(images[1].astype(int) - images[0].astype(int)).mean()
    assert 0 < diff < 40


def test_pave_68_decodes_all_5_images(fixtures_dir: Path) -> None:
    frames = load(fixtures_dir, "pave-68.bin")
    decoder = H264Decoder()
    images = [im for r in decode_all(decoder, frames) for im in r]
    assert len(images) == 5
    assert all(im.shape == (360, 640, 3) for im in images)
    assert (decoder.decoded, decoder.skipped, decoder.errors) == (5, 0, 0)


@pytest.mark.parametrize(("name", "first_idr"), [("pave.bin", 3), ("pave-68.bin", 0)])
def test_images_match_an_independent_decode(fixtures_dir: Path, name: str, first_idr: int) -> None:
    frames = load(fixtures_dir, name)
    ours = [im for r in decode_all(H264Decoder(), frames) for im in r]
    reference = reference_decode(frames[first_idr:])
    assert len(reference) == len(ours)
    for mine, ref in zip(ours, reference, strict=True):
        # the display crop: 360 rows whatever the decoder's coded height
        assert np.array_equal(mine, ref[:360, :640])


def test_gray_is_the_luma_of_the_colour_image(fixtures_dir: Path) -> None:
    frames = load(fixtures_dir, "pave-68.bin")
    grays = [im for r in decode_all(H264Decoder(gray=True), frames) for im in r]
    colours = [im for r in decode_all(H264Decoder(), frames) for im in r]
    assert len(grays) == 5
    for gray, colour in zip(grays, colours, strict=True):
        assert gray.shape == (360, 640)
        assert gray.dtype == np.uint8
        assert gray.flags["C_CONTIGUOUS"]
        # BT.601 luma of the BGR image, up to the limited-range scaling of Y
        luma = colour @ np.array([0.114, 0.587, 0.299])
        corr = np.corrcoef(gray.ravel(), luma.ravel())[0, 1]
        assert corr > 0.99


def test_corrupt_payload_is_counted_and_decoding_resumes_at_the_next_idr(
    fixtures_dir: Path,
) -> None:
    frames = load(fixtures_dir, "pave.bin")
    rng = random.Random(5)
    garbage = bytes(rng.randrange(256) for _ in range(3000))
    broken = [*frames[:6], with_payload(frames[6], garbage), *frames[7:]]
    decoder = H264Decoder()
    counts = [len(r) for r in decode_all(decoder, broken)]
    assert decoder.errors == 1
    # decoding stops at the broken frame and starts again at the IDR (index 18)
    assert counts == [0, 0, 0, 1, 1, 1, 0] + [0] * 11 + [1, 1]


def test_empty_payload_does_not_wedge_the_decoder(fixtures_dir: Path) -> None:
    frames = load(fixtures_dir, "pave-68.bin")
    decoder = H264Decoder()
    counts = [
        len(decoder.decode(f)) for f in [frames[0], with_payload(frames[1], b""), *frames[2:]]
    ]
    assert counts == [1, 0, 1, 1, 1]
    assert decoder.errors == 0


def test_random_payloads_never_raise(fixtures_dir: Path) -> None:
    frames = load(fixtures_dir, "pave-68.bin")
    rng = random.Random(11)
    decoder = H264Decoder()
    for i in range(40):
        size = rng.randrange(0, 5000)
        payload = bytes(rng.randrange(256) for _ in range(size))
        if i % 3 == 0:
            payload = b"\x00\x00\x00\x01" + payload  # look like Annex-B to go deeper
        if i % 5 == 0:
            decoder.decode(frames[0])
        frame_type = FrameType.IDR if i % 2 else FrameType.P
        result = decoder.decode(replace(with_payload(frames[1], payload), frame_type=frame_type))
        assert isinstance(result, list)
    # the decoder still works afterwards
    assert len(decoder.decode(frames[0])) == 1


def test_truncated_idr_does_not_raise(fixtures_dir: Path) -> None:
    frames = load(fixtures_dir, "pave-68.bin")
    decoder = H264Decoder()
    result = decoder.decode(with_payload(frames[0], frames[0].payload[:300]))
    assert all(im.shape == (360, 640, 3) for im in result)
    assert len(decoder.decode(frames[0])) == 1


def test_non_h264_frames_and_reset(fixtures_dir: Path) -> None:
    frames = load(fixtures_dir, "pave-68.bin")
    decoder = H264Decoder()
    assert decoder.decode(replace(frames[0], video_codec=1)) == []
    assert decoder.skipped == 1
    assert len(decoder.decode(frames[0])) == 1
    decoder.reset()
    # after a reset (reconnect) P frames wait for an IDR again
    assert decoder.decode(frames[1]) == []
    assert len(decoder.decode(frames[0])) == 1
    assert decoder.errors == 0
