"""One input for every command: a dataset folder or a ROS bag.

SYNOPSIS

    >>> from eurocalib.io import sources
    >>> with sources.open_input("rec.bag", topics={"/left/image": "cam0"}) as src:   # doctest: +SKIP
    ...     src.kind, src.cameras()
    ...     imu = src.dataset().read_table("imu0")      # the non-image sensors, as files
    ...     for t_ns, image in src.frames("cam0"):      # images streamed, never written
    ...         pass
    ('bag', ['cam0'])

A dataset folder (containing mav0/, or mav0 itself) is used as it is. A bag (data_specs/bags.md)
is read once when opened: its non-image sensors become data.csv files and sensor.yaml
templates in a temporary mav0 folder (removed on close), its cameras get a sensor.yaml (rate,
resolution) there but no data.csv and no PNGs; frames(camera) then streams the images from the
bag, with the stamps, the grey conversion and the repeated-stamp rule of `import-bag`, so a
command gives on the bag exactly what it gives on the imported folder.

A message about a bag's data names the file import-bag would write, under BAG/mav0/ (the
temporary folder never shows): `rec.bag/mav0/imu0/data.csv:120` is row 119 of the IMU topic in
stamp order. require() turns "the command needs an IMU / a camera / a tracker" into an error that
names the bag, the missing sensor and the topics it has.

For the commands: add_dataset_argument(parser) adds DATASET, --topic and --stamps;
open_from_args(args) opens args.dataset with them. imu_noise() and read_imu_noise() find the IMU
noise densities a solver weights by (a bag has none: --imu-noise-from).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import weakref
from pathlib import Path

import numpy as np

from eurocalib.errors import InputError

NOISE_KEYS = ("gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
              "accelerometer_random_walk")
# What a command needs of a sensor kind, in its messages (sensor_type -> words).
_KIND_WORDS = {"camera": "camera", "imu": "IMU", "pose": "pose tracker", "position": "position tracker"}


class _Input:
    """What both inputs share: a context manager, require(), shown()."""

    kind = ""
    path: Path
    mav0: Path

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc is not None:
            from eurocalib.util import rename_in_error

            rename_in_error(exc, self.mav0, self.shown(self.mav0))
        self.close()
        return False

    def close(self) -> None:
        pass

    def shown(self, obj):
        """OBJ (a path, a string, or dicts and lists of them) as the user should see it."""
        return obj

    def sensors(self, sensor_type: str) -> list[str]:
        return self.dataset().sensor_names(sensor_type)

    def recording_streams(self, sensors) -> list[dict]:
        """What the recording holds of each of SENSORS, for the report's summary (page's
        recording_table): {stream, kind, count, first_ns, last_ns}, a camera's frames from its
        frame list, an IMU's or tracker's samples from its data.csv; a name that is no camera, IMU
        or tracker of the recording (a ground-truth folder) and a camera without a frame list are
        left out."""
        import numpy as np

        from eurocalib import _core

        cameras = set(self.cameras())
        held = cameras | {n for k in ("imu", "pose", "position") for n in self.sensors(k)}
        out = []
        for name in dict.fromkeys(n for n in sensors if n in held):
            if name in cameras:
                listed = self.frame_list(name)
                t, kind = (None if listed is None else listed[0]), "frames"
            else:
                csv = self.mav0 / name / "data.csv"
                kind = "samples"
                t = (_core.read_timed_table(str(csv), self.dataset().sensor(name).sensor_type)["t_ns"]
                     if csv.is_file() else None)
            if t is not None and len(t):
                t = np.asarray(t, np.int64)
                out.append({"stream": name, "kind": kind, "count": int(len(t)), "first_ns": int(t.min()),
                            "last_ns": int(t.max())})
        return out

    def require(self, kinds, names=None, purpose: str = "") -> list[str]:
        """The sensors of KINDS (a sensor_type, or a tuple of them: camera, imu, pose, position) a
        command will use: NAMES (each must be one), else all of them (at least one). InputError
        otherwise, naming the input, the missing sensor and, for a bag, the topics it has and how
        to read one as that sensor."""
        kinds = (kinds,) if isinstance(kinds, str) else tuple(kinds)
        have = [n for k in kinds for n in self.sensors(k)]
        if names is None:
            if have:
                return have
            raise InputError(self._missing(kinds, None, purpose))
        names = list(names)
        for n in names:
            if n not in have:
                raise InputError(self._missing(kinds, n, purpose))
        return names

    def _missing(self, kinds: tuple, name, purpose: str) -> str:
        what = " or ".join(_KIND_WORDS.get(k, k) for k in kinds)
        why = f" for {purpose}" if purpose else ""
        ds = self.dataset()
        here = ", ".join(ds.sensor_names()) or "none"
        if name in ds.sensor_names():
            return (f"{self.mav0 / name / 'sensor.yaml'}: sensor_type {ds.sensor(name).sensor_type} "
                    f"(expected {' or '.join(kinds)})")
        if name is None:
            return f"{self.mav0}: no {what} sensor{why} (sensors here: {here})"
        return f"{self.mav0}: no {what} sensor {name}{why} (sensors here: {here})"


class DatasetInput(_Input):
    """A dataset folder. mav0: its mav0 folder; frames() reads the PNGs listed in data.csv."""

    kind = "dataset"

    def __init__(self, path: str | os.PathLike):
        from eurocalib.io.dataset import open_dataset

        self.path = Path(path)
        self._ds = open_dataset(path)
        self.mav0 = self._ds.mav0

    def dataset(self):
        """The eurocalib.io.dataset.Dataset of mav0."""
        return self._ds

    def cameras(self) -> list[str]:
        return self._ds.sensor_names("camera")

    def frame_stamps(self, camera: str) -> np.ndarray:
        """int64 ns of every frame frames(camera) yields, in that order."""
        return np.asarray(self._ds.camera_frames(camera)["t_ns"], np.int64)

    def frames(self, camera: str, jobs: int = 0, only=None):
        """Yield (t_ns, image) for every row of mav0/<camera>/data.csv (only the stamps in the
        set ONLY, if given), images as cv2.imread(IMREAD_UNCHANGED) gives them (read on `jobs`
        threads, 0: all cores). A missing or unreadable image raises InputError naming it."""
        from eurocalib.io.bags import read_image
        from eurocalib.util import ordered_map

        listing = self._ds.camera_frames(camera)

        def read(row):
            t, name = row
            return int(t), read_image(listing["dir"] / name, self.mav0 / camera / "data.csv")

        rows = zip(listing["t_ns"], listing["filename"])
        yield from ordered_map(read, (r for r in rows if only is None or int(r[0]) in only), jobs)

    def frame_list(self, camera: str):
        """(int64 stamps of the camera's frames, where they are listed) or None when the dataset
        has no image list for it (a calibration-only folder)."""
        csv = self.mav0 / camera / "data.csv"
        return (self.frame_stamps(camera), str(csv)) if csv.is_file() else None

    def describe(self) -> str:
        return f"{self.path}: dataset {self.mav0}"


class BagInput(_Input):
    """A ROS bag read as a dataset: mav0 is a temporary folder (removed by close()) with the
    non-image sensors' files and every sensor's sensor.yaml; frames() streams the images."""

    kind = "bag"

    def __init__(self, path: str | os.PathLike, topics: dict | None = None, stamps: str = "header",
                 show_progress: bool = True):
        from eurocalib.io import bags
        from eurocalib.io.dataset import open_dataset

        self.path = Path(path)
        self.stamps = stamps
        self._bag = bags.open_bag(self.path)
        self._tmp = None
        try:
            self.streams, self.skipped = bags.plan_streams(self._bag, topics)
            self._tmp = Path(tempfile.mkdtemp(prefix="eurocalib-bag-"))
            self._finalizer = weakref.finalize(self, shutil.rmtree, str(self._tmp), True)
            self.mav0 = self._tmp / "mav0"
            self.mav0.mkdir()
            self._result = bags.convert_bag(self._bag, self.streams, self.mav0, stamps=stamps, images=False,
                                            show_progress=show_progress)
            self._ds = open_dataset(self.mav0)
            self._ds.root = self.path  # what reports name as the dataset: the bag, not the temporary folder
        except BaseException:
            self.close()
            raise

    def dataset(self):
        """The eurocalib.io.dataset.Dataset of the temporary mav0 (no camera data.csv in it); its
        root is the bag."""
        return self._ds

    def cameras(self) -> list[str]:
        return self.sensors("camera")

    def _stream(self, camera: str):
        for s in self.streams:
            if s.sensor == camera and s.sensor_type == "camera":
                return s
        raise InputError(f"{self.path}: no camera {camera!r} (cameras here: {', '.join(self.cameras()) or 'none'}; "
                         "map a topic with --topic TOPIC=camN)")

    def frame_stamps(self, camera: str) -> np.ndarray:
        """int64 ns of every frame frames(camera) yields, in that order (bag order; import-bag
        writes the same stamps sorted)."""
        self._stream(camera)
        return self._result[camera]["bag_order_t_ns"]

    def frames(self, camera: str, jobs: int = 0, only=None):
        """Yield (t_ns, grey image uint8/uint16 H x W) for every message of the camera's topic in
        bag order (only the stamps in the set ONLY, if given), skipping a repeated stamp as
        import-bag does; images converted on `jobs` threads (0: all cores). A frame that cannot
        be converted, or whose size differs from the camera's resolution, raises InputError
        naming the bag, the topic and the stamp."""
        from eurocalib.io import bags
        from eurocalib.util import ordered_map

        s = self._stream(camera)
        want = tuple(self._result[camera]["size"])

        def wanted():
            seen = set()
            for _topic, msgtype, t_recv, msg in self._bag.messages([s.topic]):
                t = bags.message_stamp(msg, t_recv, self.stamps)
                if t in seen:
                    continue
                seen.add(t)
                if only is None or t in only:
                    yield t, msgtype, msg

        def convert(job):
            t, msgtype, msg = job
            try:
                img = bags.image_array(msg, msgtype)
            except bags.ImageError as e:
                raise InputError(f"{self.path}: {s.topic}: image stamped {t} ns: {e}") from None
            if (img.shape[1], img.shape[0]) != want:
                raise InputError(f"{self.path}: {s.topic}: image stamped {t} ns is {img.shape[1]} x {img.shape[0]} px, "
                                 f"the first {want[0]} x {want[1]} (expected one size per camera)")
            return t, img

        yield from ordered_map(convert, wanted(), jobs)

    def frame_list(self, camera: str):
        """(int64 stamps of the camera's frames, where they come from), as DatasetInput's."""
        return self.frame_stamps(camera), f"{self.path} topic {self._stream(camera).topic}"

    def sensors(self, sensor_type: str) -> list[str]:
        return [s.sensor for s in self.streams if s.sensor_type == sensor_type]

    def topic(self, sensor: str) -> str | None:
        return next((s.topic for s in self.streams if s.sensor == sensor), None)

    def _missing(self, kinds: tuple, name, purpose: str) -> str:
        from eurocalib.io import bags

        what = " or ".join(_KIND_WORDS.get(k, k) for k in kinds)
        types = " or ".join(t.replace("/msg/", "/") for t, k in bags.SENSOR_TYPE_OF_MSGTYPE.items() if k in kinds)
        why = f" for {purpose}" if purpose else ""
        topics = [f"{s.topic} ({s.msgtype}) read as {s.sensor}" for s in self.streams]
        topics += [f"{k['topic']} ({k['msgtype']}) skipped: {k['reason']}" for k in self.skipped]
        sensor = name or f"{bags.PREFIX_OF_SENSOR_TYPE[kinds[0]]}0"
        head = f"{self.path}: no {what} topic" + (f" read as {name}" if name else "") + why
        return (f"{head} (expected a {types} topic; topics here: {'; '.join(topics) or 'none'}; "
                f"--topic TOPIC={sensor} reads a topic as {sensor})")

    def shown(self, obj):
        """OBJ with the temporary mav0 named as BAG/mav0 (where import-bag would write it)."""
        old, new = str(self.mav0), f"{self.path}/mav0"
        if isinstance(obj, Path):
            return Path(str(obj).replace(old, new))
        if isinstance(obj, str):
            return obj.replace(old, new)
        if isinstance(obj, dict):
            return {k: self.shown(v) for k, v in obj.items()}
        if isinstance(obj, (list, tuple)):
            return type(obj)(self.shown(v) for v in obj)
        return obj

    def describe(self) -> str:
        from eurocalib.io import bags

        plan = bags.describe_plan(self.streams, self.skipped)
        return f"{self.path} ({self._bag.format}), {self.stamps} stamps:\n{plan}"

    def close(self) -> None:
        bag, self._bag = getattr(self, "_bag", None), None
        if bag is not None:
            bag.close()
        fin = getattr(self, "_finalizer", None)
        if fin is not None:
            fin()


def open_input(path: str | os.PathLike, topics: dict | None = None, stamps: str = "header",
               show_progress: bool = True):
    """A DatasetInput for a dataset folder, a BagInput for a bag (bags.is_bag). Use as a
    context manager: a bag's temporary folder is removed on exit.

    topics {topic: sensor} and stamps ("header" | "receive") apply to bags only.
    """
    from eurocalib.io import bags

    if bags.is_bag(path):
        return BagInput(path, topics=topics, stamps=stamps, show_progress=show_progress)
    if topics:
        raise InputError(f"{path}: --topic applies to bags only (this is a dataset folder)")
    if stamps != "header":
        raise InputError(f"{path}: --stamps applies to bags only (this is a dataset folder)")
    return DatasetInput(path)


DATASET_HELP = ("dataset folder (containing mav0/, or mav0 itself) or a ROS bag (.bag, a ROS 2 bag folder, "
                ".db3 or .mcap; images are streamed from it, nothing is written beside it)")


def add_dataset_argument(p) -> None:
    """DATASET (a folder or a bag) and the bag options, for every command that reads a recording."""
    p.add_argument("dataset", metavar="DATASET", help=DATASET_HELP)
    add_bag_arguments(p)


def add_bag_arguments(p) -> None:
    """--topic and --stamps, for every command whose DATASET may be a bag."""
    from eurocalib.io.bags import STAMPS

    p.add_argument("--topic", action="append", default=None, metavar="TOPIC=SENSOR",
                   help="bag input: read TOPIC as SENSOR (camN, imuN, viconN, leicaN), repeatable; only the "
                        "named topics are read (default: EuRoC's topic names, then every supported topic by "
                        "type in sorted order)")
    p.add_argument("--stamps", choices=STAMPS, default="header",
                   help="bag input: message time from the header stamp (default) or the bag's receive time")


def open_from_args(args, attr: str = "dataset"):
    """open_input(args.<attr>) with the --topic / --stamps of add_bag_arguments; prints a bag's
    topic mapping on stderr."""
    from eurocalib.io.bags import parse_topic_mapping

    src = open_input(getattr(args, attr), topics=parse_topic_mapping(getattr(args, "topic", None)) or None,
                     stamps=getattr(args, "stamps", "header"))
    if src.kind == "bag":
        print(src.describe(), file=sys.stderr)
    return src


# ---------------------------------------------------------------------------------------------
# IMU noise densities: what the solvers weight the IMU by.

def read_imu_noise(path: str | os.PathLike, imu: str = "imu0"):
    """(ImuNoise, the file it came from) of PATH: a folder holding mav0/<imu>/sensor.yaml (an
    `eurocalib imu-noise` output, any dataset) or a YAML file with the four keys at its top level
    or under IMU (a Kalibr imu.yaml, a sensor.yaml). Every density must be a number > 0;
    InputError naming the file and the line otherwise."""
    import math

    from eurocalib.io.dataset import ImuNoise
    from eurocalib.io.yamlio import load_yaml_with_lines
    from eurocalib.util import resolve_mav0

    p = Path(path)
    if p.is_dir():
        try:
            p = resolve_mav0(p) / imu / "sensor.yaml"
        except InputError:
            raise InputError(f"{path}: no mav0/ folder (expected an `eurocalib imu-noise` output, a dataset "
                             f"with mav0/{imu}/sensor.yaml, or a Kalibr imu.yaml)") from None
        if not p.is_file():
            raise InputError(f"{p}: no such file (expected the noise densities of {imu}: an `eurocalib imu-noise` "
                             "output or a dataset folder)")
    elif not p.is_file():
        raise InputError(f"{p}: no such file or folder (expected an `eurocalib imu-noise` output, a dataset "
                         f"with mav0/{imu}/sensor.yaml, or a Kalibr imu.yaml)")
    data, line_of = load_yaml_with_lines(p)
    where: list = []
    if isinstance(data, dict) and not any(k in data for k in NOISE_KEYS) and isinstance(data.get(imu), dict):
        data, where = data[imu], [imu]  # results files that nest the IMU under its name
    if not isinstance(data, dict):
        raise InputError(f"{p}: not a YAML mapping (expected {', '.join(NOISE_KEYS)})")
    n = ImuNoise()
    for k in NOISE_KEYS:
        line = line_of(where + [k])
        if k not in data:
            raise InputError(f"{p}:{line}: no {k} (expected the four noise densities {', '.join(NOISE_KEYS)})")
        v = data[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            unmeasured = " (0: not measured)" if v == 0 else ""
            raise InputError(f"{p}:{line}: {k} = {v!r}{unmeasured} (expected a number > 0, a continuous-time density)")
        setattr(n, k, float(v))
    return n, p


def imu_noise(src, imu: str, imu_noise_from=None):
    """(ImuNoise, the file it came from) for IMU of SRC: from IMU_NOISE_FROM (read_imu_noise)
    when given, else from the input's own sensor.yaml. InputError when that has none or a 0
    (import-bag's templates say "not yet measured"; a bag carries no noise at all), saying how to
    get real values."""
    if imu_noise_from is not None:
        return read_imu_noise(imu_noise_from, imu)
    sources = (f"an `eurocalib imu-noise` output (run on a static recording of this IMU), a Kalibr imu.yaml, "
               f"or a dataset whose mav0/{imu}/sensor.yaml has them")
    sensor = src.dataset().sensor(imu)
    path = src.shown(src.mav0 / imu / "sensor.yaml")
    n = sensor.imu_noise
    zero = [k for k in NOISE_KEYS if n is not None and float(getattr(n, k)) == 0]
    if src.kind == "bag" and (n is None or zero):
        raise InputError(f"{src.path}: a bag carries no IMU noise densities for {imu} ({src.topic(imu)}) "
                         f"(expected --imu-noise-from: {sources})")
    if n is None:
        raise InputError(f"{path}: no noise densities (expected {', '.join(NOISE_KEYS)}, or --imu-noise-from: "
                         f"{sources})")
    if zero:
        raise InputError(f"{path}: {zero[0]} = 0, i.e. not measured (expected the IMU's noise densities: "
                         f"--imu-noise-from {sources}; `eurocalib imu-noise` measures them)")
    return n, path
