"""The one packaging detail pyproject.toml cannot say: the example missions live in the top-level
``missions/`` folder (the design card's layout) and install as ``gcs_planner/missions``, so
``gcs-planner check small`` finds them in an installed package too. Everything else is in
pyproject.toml; the packages are still found automatically."""

from setuptools import find_packages, setup

setup(
    packages=[*find_packages(include=["gcs_planner*", "vehicles_sim*"]), "gcs_planner.missions"],
    package_dir={"gcs_planner.missions": "missions"},
)
