"""Settings of one dataset render, and parsers for their command-line forms."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from riskmap.data.schemas import MAX_IMAGE_SIDE

# People per layout of the built-in scene: MIN, MAX of a uniform count.
PEOPLE = (2, 6)
DENOISE_PREFILTERS = ("ACCURATE", "FAST", "NONE")
# The most images of one dataset: a thousand times the paper's 10 000 (a sequence's
# sequence.json lists every frame, and the renders fill the disk long before).
MAX_IMAGES = 10**7
# Scenario drives of --sequence --scenario (riskmap.render.scenarios), one layout each.
SCENARIOS = ("crossing", "head_on", "overtaking", "standing", "group", "narrow_aisle")


class RenderError(RuntimeError):
    """A scene or a setting cannot produce the requested dataset."""


@dataclass
class RenderSettings:
    """Everything that decides a rendered dataset.

    Angles are in degrees: ``yaw`` about the world z axis (0 = looking along +x), ``pitch``
    up from the horizontal, ``roll`` about the optical axis. ``focal_mm``/``sensor_mm`` give
    the pinhole intrinsics (sensor width, horizontal fit). ``min_coverage`` is the fraction
    of image pixels (0..1) that annotated objects must cover. ``people`` (MIN, MAX) applies
    to the built-in scene only. ``distractors``: the built-in hall holds procedural objects of
    no class instead (:mod:`riskmap.render.distractors`; for the distractor base weights).

    ``sequence``: the images are the consecutive frames of one robot drive through one
    built-in factory layout (:mod:`riskmap.render.sequence`), frame k at k / ``fps`` seconds,
    the robot at ``robot_speed`` m/s, its people walking. All frames are in layout 0:
    ``images_per_layout`` is raised to ``num_images``. The camera pose follows the path, so
    ``min_objects``, ``min_coverage``, ``max_attempts`` and the angle intervals do not apply.

    ``scenarios`` (with ``sequence``): one drive per name of :data:`SCENARIOS`, drive i in
    layout i with the scenario's people placed relative to the robot's path
    (:mod:`riskmap.render.scenarios`); ``num_images`` counts the frames of all drives, so
    each drive has ``num_images / len(scenarios)`` frames (``images_per_layout`` is set to
    that).
    """

    out: Path
    num_images: int = 100
    width: int = 1280
    height: int = 720
    samples: int = 600
    denoise: bool = False
    # Cycles' OIDN prefilter of the albedo and normal passes (DENOISE_PREFILTERS). FAST skips
    # the cleaning of those passes: 0.86 vs 1.39 s per 256x192 image at 4 samples, a fixed
    # cost per render (docs/rendering.md).
    denoise_prefilter: str = "ACCURATE"
    seed: int = 0
    images_per_layout: int = 100
    people: tuple[int, int] = PEOPLE
    distractors: bool = False
    scene: Path | None = None
    camera_mesh: str | None = None
    camera_group: str = "camera"
    camera_threshold: float = 0.5
    hdri: Path | None = None
    hdri_strength: float = 1.0
    min_objects: int = 2
    min_coverage: float = 0.1
    yaw: tuple[float, float] = (-180.0, 180.0)
    pitch: tuple[float, float] = (-15.0, 10.0)
    roll: tuple[float, float] = (-5.0, 5.0)
    focal_mm: float = 24.0
    sensor_mm: float = 36.0
    max_attempts: int = 60
    check_grid: tuple[int, int] = (16, 9)
    shard: tuple[int, int] = (0, 1)
    sequence: bool = False
    fps: float = 10.0
    robot_speed: float = 1.0
    scenarios: tuple[str, ...] = ()
    device: str = "CPU"
    threads: int = 0
    progress: bool = True

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        if self.scene is not None:
            self.scene = Path(self.scene)
        if self.hdri is not None:
            self.hdri = Path(self.hdri)
        self.scenarios = tuple(self.scenarios)
        n = len(self.scenarios)
        if self.sequence and n and self.num_images % n == 0:  # one layout per drive
            self.images_per_layout = self.num_images // n
        elif self.sequence:  # one layout holds the whole sequence
            self.images_per_layout = max(self.images_per_layout, self.num_images)
        self.validate()

    def validate(self) -> None:
        def bad(msg: str) -> None:
            raise RenderError(msg)

        if not 1 <= self.num_images <= MAX_IMAGES:
            bad(f"--num-images must be 1 .. {MAX_IMAGES:.0e}, got {self.num_images}")
        if self.seed < 0:
            bad(f"--seed must be >= 0 (a numpy seed), got {self.seed}")
        if self.width < 8 or self.height < 8:
            bad(f"--resolution must be at least 8x8 pixels, got {self.width}x{self.height}")
        if max(self.width, self.height) > MAX_IMAGE_SIDE:
            bad(f"--resolution {self.width}x{self.height}: at most {MAX_IMAGE_SIDE} pixels a "
                "side (the largest image a camera file may hold)")
        if self.samples < 1:
            bad(f"--samples must be >= 1, got {self.samples}")
        if self.denoise_prefilter not in DENOISE_PREFILTERS:
            bad(f"--denoise-prefilter must be one of {', '.join(DENOISE_PREFILTERS)}, got "
                f"{self.denoise_prefilter!r}")
        if self.images_per_layout < 1:
            bad(f"--images-per-layout must be >= 1, got {self.images_per_layout}")
        if not 0.0 <= self.min_coverage <= 1.0:
            bad(f"--min-coverage is a fraction of the image in [0, 1], got {self.min_coverage}")
        lo, hi = self.people
        if not 0 <= lo <= hi:
            bad(f"--people needs 0 <= MIN <= MAX, got {lo},{hi}")
        if self.min_objects < 0:
            bad(f"--min-objects must be >= 0, got {self.min_objects}")
        if not 0.0 < self.camera_threshold <= 1.0:
            bad(f"--camera-threshold must be in (0, 1], got {self.camera_threshold}")
        for name in ("yaw", "pitch", "roll"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                bad(f"--{name} interval needs MIN <= MAX in degrees, got {lo},{hi}")
        if not (-90.0 < self.pitch[0] and self.pitch[1] < 90.0):
            bad(f"--pitch must stay inside (-90, 90) degrees, got {self.pitch}")
        i, n = self.shard
        if n < 1 or not 0 <= i < n:
            bad(f"--shard I/N needs 0 <= I < N, got {i}/{n}")
        # Options that cannot go together first: their message holds whatever the files are.
        if self.sequence and self.scene is not None:
            bad("--sequence drives through the built-in factory hall; it cannot be combined "
                "with --scene")
        if self.sequence and self.distractors:
            bad("--sequence drives among the built-in factory's people; it cannot be combined "
                "with --distractors")
        if self.scene is not None and not self.scene.is_file():
            bad(f"--scene {self.scene}: file not found")
        if self.scene is not None and self.distractors:
            bad("--distractors fills the built-in hall; it cannot be combined with --scene")
        if self.scene is not None and self.scene.suffix.lower() != ".blend":
            bad(f"--scene {self.scene}: expected a .blend file")
        if self.scene is not None and not _is_blend_file(self.scene):
            bad(f"--scene {self.scene}: not a Blender file (no .blend header); save the scene "
                "from Blender (File > Save As) and pass that file")
        if self.hdri is not None:
            if not self.hdri.is_file():
                bad(f"--hdri {self.hdri}: file not found")
            if self.hdri.suffix.lower() not in (".hdr", ".exr"):
                bad(f"--hdri {self.hdri}: expected a .hdr or .exr file")
        if self.hdri is not None and not _has_magic(self.hdri, (b"#?", b"\x76\x2f\x31\x01")):
            bad(f"--hdri {self.hdri}: neither a Radiance .hdr nor an OpenEXR file (no header); "
                "pass an HDR environment image")
        if not (math.isfinite(self.hdri_strength) and self.hdri_strength >= 0):
            bad(f"--hdri-strength must be a number >= 0, got {self.hdri_strength}")
        if not (math.isfinite(self.focal_mm) and self.focal_mm > 0):
            bad(f"--focal-mm must be a positive focal length in mm, got {self.focal_mm}")
        if self.threads < 0:
            bad(f"--threads must be >= 0 (0: all cores), got {self.threads}")
        if self.max_attempts < 1:
            bad(f"--max-attempts must be >= 1, got {self.max_attempts}")
        if self.device not in ("CPU", "GPU"):
            bad(f"--device must be CPU or GPU, got {self.device}")
        if not (math.isfinite(self.fps) and self.fps > 0):
            bad(f"--fps must be a positive number of frames per second, got {self.fps}")
        if not (math.isfinite(self.robot_speed) and self.robot_speed > 0):
            bad(f"--speed must be a positive robot speed in m/s, got {self.robot_speed}")
        unknown = [name for name in self.scenarios if name not in SCENARIOS]
        if unknown:
            bad(f"unknown scenario {unknown[0]!r}; valid scenarios: {', '.join(SCENARIOS)}")
        if self.scenarios and not self.sequence:
            bad("--scenario sets the drives of a --sequence render; add --sequence or drop it")
        if self.scenarios and self.num_images % len(self.scenarios):
            bad(f"{len(self.scenarios)} scenario drives need a frame count that is a multiple "
                f"of {len(self.scenarios)}, got {self.num_images} images in all")

    @property
    def frames_per_drive(self) -> int:
        """Frames of one drive: ``num_images`` split over the scenario drives, else all."""
        return self.num_images // len(self.scenarios) if self.scenarios else self.num_images

    def layout_of(self, image: int) -> int:
        return image // self.images_per_layout

    def shard_images(self) -> list[int]:
        """Global image numbers of this shard: image k belongs to shard k mod n."""
        i, n = self.shard
        return list(range(i, self.num_images, n))


def _has_magic(path: Path, magics: tuple[bytes, ...]) -> bool:
    """Whether the file starts with one of ``magics`` (a format's header bytes)."""
    try:
        with open(path, "rb") as f:
            head = f.read(max(len(m) for m in magics))
    except OSError:
        return False
    return any(head.startswith(m) for m in magics)


def parse_resolution(text: str) -> tuple[int, int]:
    """``"1280x720"`` -> (1280, 720) pixels."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise RenderError(f"--resolution {text!r}: expected WIDTHxHEIGHT, e.g. 1280x720") from None
    return w, h


def parse_shard(text: str) -> tuple[int, int]:
    """``"2/8"`` -> (2, 8); ``"auto"``: the SLURM array task id / task count."""
    if text == "auto":
        try:
            return int(os.environ["SLURM_ARRAY_TASK_ID"]), int(os.environ["SLURM_ARRAY_TASK_COUNT"])
        except (KeyError, ValueError):
            raise RenderError(
                "--shard auto needs SLURM_ARRAY_TASK_ID and SLURM_ARRAY_TASK_COUNT "
                "(run it as a SLURM array task) or give --shard I/N"
            ) from None
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise RenderError(f"--shard {text!r}: expected I/N, e.g. 0/4") from None
    return i, n


def parse_interval(text: str, name: str) -> tuple[float, float]:
    """``"-15,10"`` -> (-15.0, 10.0) degrees."""
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise RenderError(f"--{name} {text!r}: expected MIN,MAX in degrees, e.g. -15,10") from None
    return lo, hi


# The first bytes of a .blend file: Blender's own header, or a gzip or zstd compressed one.
BLEND_MAGICS = (b"BLENDER", b"\x1f\x8b", b"\x28\xb5\x2f\xfd")


def _is_blend_file(path: Path) -> bool:
    """Whether ``path`` starts like a .blend file (checked before Blender is started)."""
    try:
        with open(path, "rb") as f:
            head = f.read(7)
    except OSError:
        return True  # unreadable: Blender's (or the guard's) error names it
    return head.startswith(BLEND_MAGICS)


def parse_scenarios(text: str) -> tuple[str, ...]:
    """``"crossing,standing"`` -> ("crossing", "standing"); every name one of SCENARIOS."""
    names = tuple(v.strip() for v in text.split(","))
    for name in names:
        if name not in SCENARIOS:
            shown = repr(name) if name else "'' (an empty name)"
            raise RenderError(f"--scenario: unknown scenario {shown}; valid scenarios: "
                              f"{', '.join(SCENARIOS)}")
    return names


def parse_people(text: str) -> tuple[int, int]:
    """``"2,6"`` -> (2, 6) people per layout."""
    try:
        lo, hi = (int(v) for v in text.split(","))
    except ValueError:
        raise RenderError(f"--people {text!r}: expected MIN,MAX counts, e.g. 2,6") from None
    return lo, hi
