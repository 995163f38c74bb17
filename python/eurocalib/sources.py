"""One input for every command: a dataset folder or a ROS bag.

SYNOPSIS

    >>> from eurocalib import sources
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

For the commands: add_bag_arguments(parser) adds --topic and --stamps; open_from_args(args)
opens args.dataset with them.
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


class DatasetInput:
    """A dataset folder. mav0: its mav0 folder; frames() reads the PNGs listed in data.csv."""

    kind = "dataset"

    def __init__(self, path: str | os.PathLike):
        from eurocalib.dataset import open_dataset

        self.path = Path(path)
        self._ds = open_dataset(path)
        self.mav0 = self._ds.mav0

    def dataset(self):
        """The eurocalib.dataset.Dataset of mav0."""
        return self._ds

    def cameras(self) -> list[str]:
        return self._ds.sensor_names("camera")

    def frame_stamps(self, camera: str) -> np.ndarray:
        """int64 ns of every frame frames(camera) yields, in that order."""
        return np.asarray(self._ds.camera_frames(camera)["t_ns"], np.int64)

    def frames(self, camera: str, jobs: int = 0):
        """Yield (t_ns, image) for every row of mav0/<camera>/data.csv, images as
        cv2.imread(IMREAD_UNCHANGED) gives them (read on `jobs` threads, 0: all cores).
        A missing or unreadable image raises InputError naming it."""
        from eurocalib._util import ordered_map
        from eurocalib.bags import read_image

        listing = self._ds.camera_frames(camera)

        def read(row):
            t, name = row
            return int(t), read_image(listing["dir"] / name, self.mav0 / camera / "data.csv")

        yield from ordered_map(read, zip(listing["t_ns"], listing["filename"]), jobs)

    def describe(self) -> str:
        return f"{self.path}: dataset {self.mav0}"

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class BagInput:
    """A ROS bag read as a dataset: mav0 is a temporary folder (removed by close()) with the
    non-image sensors' files and every sensor's sensor.yaml; frames() streams the images."""

    kind = "bag"

    def __init__(self, path: str | os.PathLike, topics: dict | None = None, stamps: str = "header",
                 show_progress: bool = True):
        from eurocalib import bags
        from eurocalib.dataset import open_dataset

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
        except BaseException:
            self.close()
            raise

    def dataset(self):
        """The eurocalib.dataset.Dataset of the temporary mav0 (no camera data.csv in it)."""
        return self._ds

    def cameras(self) -> list[str]:
        return [s.sensor for s in self.streams if s.sensor_type == "camera"]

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

    def frames(self, camera: str, jobs: int = 0):
        """Yield (t_ns, grey image uint8/uint16 H x W) for every message of the camera's topic in
        bag order, skipping a repeated stamp as import-bag does; images converted on `jobs`
        threads (0: all cores). A frame that cannot be converted, or whose size differs from
        the camera's resolution, raises InputError naming the bag, the topic and the stamp."""
        from eurocalib import bags
        from eurocalib._util import ordered_map

        s = self._stream(camera)
        want = tuple(self._result[camera]["size"])

        def wanted():
            seen = set()
            for topic, msgtype, t_recv, msg in self._bag.messages([s.topic]):
                t = bags.message_stamp(msg, t_recv, self.stamps)
                if t in seen:
                    continue
                seen.add(t)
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

    def describe(self) -> str:
        from eurocalib import bags

        plan = bags.describe_plan(self.streams, self.skipped)
        return f"{self.path} ({self._bag.format}), {self.stamps} stamps:\n{plan}"

    def close(self) -> None:
        bag, self._bag = getattr(self, "_bag", None), None
        if bag is not None:
            bag.close()
        fin = getattr(self, "_finalizer", None)
        if fin is not None:
            fin()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def open_input(path: str | os.PathLike, topics: dict | None = None, stamps: str = "header",
               show_progress: bool = True):
    """A DatasetInput for a dataset folder, a BagInput for a bag (bags.is_bag). Use as a
    context manager: a bag's temporary folder is removed on exit.

    topics {topic: sensor} and stamps ("header" | "receive") apply to bags only.
    """
    from eurocalib import bags

    if bags.is_bag(path):
        return BagInput(path, topics=topics, stamps=stamps, show_progress=show_progress)
    if topics:
        raise InputError(f"{path}: --topic applies to bags only (this is a dataset folder)")
    if stamps != "header":
        raise InputError(f"{path}: --stamps applies to bags only (this is a dataset folder)")
    return DatasetInput(path)


def add_bag_arguments(p) -> None:
    """--topic and --stamps, for every command whose DATASET may be a bag."""
    from eurocalib.bags import STAMPS

    p.add_argument("--topic", action="append", default=None, metavar="TOPIC=SENSOR",
                   help="bag input: read TOPIC as SENSOR (camN, imuN, viconN, leicaN), repeatable; only the "
                        "named topics are read (default: EuRoC's topic names, then every supported topic by "
                        "type in sorted order)")
    p.add_argument("--stamps", choices=STAMPS, default="header",
                   help="bag input: message time from the header stamp (default) or the bag's receive time")


def open_from_args(args, attr: str = "dataset"):
    """open_input(args.<attr>) with the --topic / --stamps of add_bag_arguments; prints a bag's
    topic mapping on stderr."""
    from eurocalib.bags import parse_topic_mapping

    src = open_input(getattr(args, attr), topics=parse_topic_mapping(getattr(args, "topic", None)) or None,
                     stamps=getattr(args, "stamps", "header"))
    if src.kind == "bag":
        print(src.describe(), file=sys.stderr)
    return src
