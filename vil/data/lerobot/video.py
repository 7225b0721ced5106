"""Video streams of a LeRobotDataset through PyAV, the library LeRobot encodes and (as its `pyav`
backend) decodes with: `VideoSpec` (an encoding, conf/video/*.yaml), `VideoWriter` (one camera's mp4
files, episodes appended LeRobot's way), `video_info` (the `info` block LeRobot records for a video
feature) and `VideoReader` (one camera's frames, episode by episode, decoded in order)."""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from vil.data.lerobot.schema import VIDEO_PATH

__all__ = ["VideoReader", "VideoSpec", "VideoWriter", "video_info"]


@dataclass(frozen=True)
class VideoSpec:
    """How a camera's frames are encoded (conf/video/<name>.yaml)."""

    name: str
    codec: str
    pix_fmt: str
    lossless: bool
    options: dict[str, str] = field(default_factory=dict)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> VideoSpec:
        import av

        spec = cls(
            name=str(cfg["name"]),
            codec=str(cfg["codec"]),
            pix_fmt=str(cfg["pix_fmt"]),
            lossless=bool(cfg["lossless"]),
            options={str(k): str(v) for k, v in (cfg.get("options") or {}).items()},
        )
        try:
            av.codec.Codec(spec.codec, "w")
        except Exception:
            valid = sorted(c for c in av.codecs_available if _encodes_video(c))
            raise ValueError(
                f"video codec {spec.codec!r} (video={spec.name}) is not an encoder of this PyAV build; "
                f"valid video encoders: {valid}"
            ) from None
        return spec


def _encodes_video(name: str) -> bool:
    import av

    try:
        return av.codec.Codec(name, "w").type == "video"
    except Exception:
        return False


class VideoWriter:
    """One camera's mp4 files, LeRobot's way: each episode encoded on its own (so it starts on a keyframe
    and its size is known), then its packets copied onto the end of the current file, shifted to follow
    the frames before it (frame k of a file at k / fps); the next file is begun once the current one
    would reach `max_mb` (lerobot_dataset.py::_save_episode_video's rule)."""

    def __init__(self, root: Path, key: str, fps: int, spec: VideoSpec, max_mb: float, chunks_size: int):
        self.root, self.key, self.fps, self.spec = root, key, fps, spec
        self.max_bytes, self.chunks_size = max_mb * 1024**2, chunks_size
        self.chunk, self.file, self.frames, self.bytes = 0, 0, 0, 0
        self.container = self.stream = None

    @property
    def path(self) -> Path:
        rel = VIDEO_PATH.format(video_key=self.key, chunk_index=self.chunk, file_index=self.file)
        return self.root / rel

    def write_episode(self, frames: np.ndarray) -> dict[str, Any]:
        """Append (T, H, W, 3) uint8 frames; returns the episode's videos/<key>/* columns."""
        import av

        part = self.root / f"{self.key}.episode.mp4"
        self._encode(part, frames)
        size = part.stat().st_size
        if self.container is not None and self.bytes + size >= self.max_bytes:
            self.close()
            self.file += 1
            if self.file == self.chunks_size:
                self.chunk, self.file = self.chunk + 1, 0
        start = self.frames
        with av.open(str(part)) as src:
            ist = src.streams.video[0]
            if self.container is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self.container = av.open(str(self.path), "w", options={"movflags": "faststart"})
                self.stream = self.container.add_stream_from_template(ist, opaque=True)
                self.stream.time_base = ist.time_base
                self.frames = self.bytes = start = 0
            shift = round(Fraction(start, self.fps) / ist.time_base)
            for packet in src.demux(ist):
                if packet.dts is None:  # the demuxer's flush packet
                    continue
                packet.pts, packet.dts = packet.pts + shift, packet.dts + shift
                packet.stream = self.stream
                self.container.mux(packet)
        part.unlink()
        self.frames += len(frames)
        self.bytes += size
        p = f"videos/{self.key}/"
        return {
            p + "chunk_index": self.chunk,
            p + "file_index": self.file,
            p + "from_timestamp": start / self.fps,
            p + "to_timestamp": self.frames / self.fps,
        }

    def _encode(self, path: Path, frames: np.ndarray) -> None:
        import av

        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its settings on stderr unless told not to
        with av.open(str(path), "w") as c:
            stream = c.add_stream(self.spec.codec, self.fps, options=self.spec.options)
            stream.pix_fmt = self.spec.pix_fmt
            stream.height, stream.width = frames.shape[1:3]
            stream.time_base = Fraction(1, self.fps)
            for k, im in enumerate(frames):
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(im), format="rgb24")
                frame.pts, frame.time_base = k, Fraction(1, self.fps)
                c.mux(stream.encode(frame))
            c.mux(stream.encode())

    def close(self) -> None:
        if self.container is not None:
            self.container.close()
            self.container = self.stream = None


def video_info(path: Path) -> dict[str, Any]:
    """The `info` block LeRobot records for a video feature (video_utils.get_video_info's fields)."""
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        return {
            "video.height": s.height,
            "video.width": s.width,
            "video.codec": s.codec_context.codec.canonical_name,
            "video.pix_fmt": s.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": int(s.base_rate),
            "video.channels": 3,
            "has_audio": False,
        }


class VideoReader:
    """One camera's frames, episode by episode: decodes its mp4 files in order, reopening a file only
    when an episode starts before the decoder's position."""

    def __init__(self, root: Path, template: str, key: str, fps: int):
        self.root, self.template, self.key, self.fps = root, template, key, fps
        self.tol = 0.5 / fps  # frames sit at k / fps: anything nearer to one frame time is that frame
        self.at: tuple[int, int] | None = None
        self.frames: Iterator | None = None
        self.pending = None  # (time, frame) decoded but not yet used
        self.container = None

    def _open(self, chunk: int, file: int) -> None:
        import av

        self.close()
        path = self.root / self.template.format(video_key=self.key, chunk_index=chunk, file_index=file)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: video file of {self.key} missing (episodes table names it)")
        self.container = av.open(str(path))
        self.frames = (
            (float(f.pts * f.time_base), f) for f in self.container.decode(self.container.streams.video[0])
        )
        self.at, self.pending = (chunk, file), None

    def episode(self, ep: int, chunk: int, file: int, start: float, n: int) -> np.ndarray:
        """Frames start, start + 1/fps, ... (n of them) of file (chunk, file): (n, H, W, 3) uint8."""
        if self.at != (chunk, file) or (self.pending is not None and self.pending[0] > start + self.tol):
            self._open(chunk, file)
        out = []
        while len(out) < n:
            item = self.pending if self.pending is not None else next(self.frames, None)
            self.pending = None
            if item is None:
                raise ValueError(
                    f"episode {ep}: {self.key} ends after {len(out)} of its {n} frames "
                    f"(file {self.at}, from_timestamp {start:.4f} s)"
                )
            t, frame = item
            want = start + len(out) / self.fps
            if t < want - self.tol:
                continue  # an earlier episode's frame
            if t > want + self.tol:
                raise ValueError(
                    f"episode {ep}: {self.key} has no frame at {want:.4f} s (next one at {t:.4f} s): "
                    f"the video does not hold a frame every 1/{self.fps} s"
                )
            out.append(frame.to_ndarray(format="rgb24"))
        return np.stack(out)

    def close(self) -> None:
        if self.container is not None:
            self.container.close()
            self.container = None
