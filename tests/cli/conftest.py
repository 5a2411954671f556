"""The CLI tests share the runner tests' scenes."""

from tests.experiment.conftest import register_planner, two_scenes  # noqa: F401
