"""Vision speed: the benchmark lives in vision_server/bench.py (so `python -m vision_server bench` works
from any directory); this keeps `python -m bench.vision_bench` working."""

from vision_server.bench import bench, main  # noqa: F401

if __name__ == "__main__":
    main()
