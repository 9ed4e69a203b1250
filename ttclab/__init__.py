"""ttclab: time-to-collision obstacle avoidance from monocular RGB video, reproducible and inspectable."""

__version__ = "0.1.0"
