"""The errors of writing, reading and recovering rosbag2 directories."""


class BagError(Exception):
    """A bag cannot be written, read or recovered as asked."""


class BagExistsError(BagError, FileExistsError):
    """The output directory exists already; bags are never overwritten."""


class UnknownMessageTypeError(BagError, ValueError):
    """The message type has no definition in rosbags' ROS 2 Jazzy typestore."""
