"""ROS bags in and out, without ROS (the library behind `import-bag`, `export-bag` and bags as DATASET).

SYNOPSIS

    >>> from eurocalib.io import bags
    >>> report = bags.import_bag("rec.bag", "DATASET")                         # doctest: +SKIP
    >>> report["sensors"]["cam0"]["topic"], report["sensors"]["cam0"]["messages"]  # doctest: +SKIP
    ('/cam0/image_raw', 2912)
    >>> bags.export_bag("DATASET", "out.bag")                                  # doctest: +SKIP
    >>> with bags.open_bag("rec_ros2/") as bag:                                # doctest: +SKIP
    ...     streams, skipped = bags.plan_streams(bag, {"/left/image": "cam0"})

Bags are read and written with `rosbags` (pure Python): ROS 1 `.bag` files and ROS 2 bags (a
folder with metadata.yaml, or a bare `.db3` / `.mcap` file). What is read, how images become
grey, which stamps are used and what an import writes: data_specs/bags.md.

Every bag problem (missing, truncated or corrupt, unknown message type or encoding, a topic
that is not there) raises InputError naming the bag and the topic; outputs are written into a
staging folder beside the target and renamed into place at the end, so an interrupted or failed
run leaves nothing that looks complete.
"""

from eurocalib.io.bags.exporter import export_bag, export_topic  # noqa: F401
from eurocalib.io.bags.importer import convert_bag, import_bag, write_template_sensor_yaml  # noqa: F401
from eurocalib.io.bags.messages import encode_png, image_array, message_stamp, message_values, read_image  # noqa: F401
from eurocalib.io.bags.topics import (  # noqa: F401
    COMPRESSED_IMAGE,
    EUROC_TOPICS,
    IMAGE,
    IMU,
    POINT_STAMPED,
    POSE_STAMPED,
    PREFIX_OF_SENSOR_TYPE,
    RAW_ENCODINGS,
    SENSOR_TYPE_OF_MSGTYPE,
    SENSOR_TYPE_OF_PREFIX,
    STAMPS,
    TRANSFORM_STAMPED,
    Bag,
    ImageError,
    Stream,
    bag_format,
    describe_plan,
    is_bag,
    open_bag,
    parse_topic_mapping,
    plan_streams,
    sensor_type_of_name,
)
