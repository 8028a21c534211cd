"""Where the package's data files are: scenarios, CSV references and node parameter files.

Looked up, in order: the source tree of a checkout (``<repo>/config``), the
ament index of a colcon or ROS install (``get_package_share_directory``,
found through ``AMENT_PREFIX_PATH``), and the install prefix next to this
module (``<prefix>/share/mwmr_control/config``, which a pip or colcon install
has even when no setup script was sourced).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import yaml

from mwmr_control.validation import ConfigError

PACKAGE = "mwmr_control"
_SOURCE_TREE = Path(__file__).resolve().parent.parent


def config_dirs() -> list[Path]:
    """Candidate ``config`` folders, most specific first (existing ones only, no duplicates)."""
    candidates = [_SOURCE_TREE / "config"]
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            candidates.append(Path(get_package_share_directory(PACKAGE)) / "config")
        except (PackageNotFoundError, ValueError, LookupError, OSError):
            pass  # not in the index, or AMENT_PREFIX_PATH unset (no ROS setup sourced)
    except ImportError:  # a plain Python install without the ament index
        pass
    # <prefix>/lib/pythonX.Y/site-packages/mwmr_control -> <prefix>/share/mwmr_control/config
    for parent in Path(__file__).resolve().parents:
        if parent.name == "lib" or parent.name.startswith("python"):
            continue
        if (parent / "share" / PACKAGE / "config").is_dir():
            candidates.append(parent / "share" / PACKAGE / "config")
            break
    candidates.append(Path(sys.prefix) / "share" / PACKAGE / "config")
    seen: list[Path] = []
    for path in candidates:
        if path.is_dir() and path.resolve() not in [p.resolve() for p in seen]:
            seen.append(path)
    return seen


#: The Fast DDS participant profile shipped in ``config/dds`` (discovery timing only).
DDS_PROFILE = "dds/fastdds_discovery.xml"


def dds_profile_path() -> Path | None:
    """The shipped Fast DDS profile (:data:`DDS_PROFILE`) in the first config folder that has it, or None."""
    for directory in config_dirs():
        if (directory / DDS_PROFILE).is_file():
            return directory / DDS_PROFILE
    return None


def dds_profile_env(env: dict[str, str]) -> dict[str, str]:
    """``env`` with the shipped Fast DDS profile, unless it already names a profile file."""
    profile = dds_profile_path()
    if profile is not None and not env.get("FASTRTPS_DEFAULT_PROFILES_FILE") \
            and not env.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        env = dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile), FASTDDS_DEFAULT_PROFILES_FILE=str(profile))
    return env


def scenario_dirs() -> list[Path]:
    """Folders holding named scenarios (``<config>/scenarios``)."""
    return [d / "scenarios" for d in config_dirs() if (d / "scenarios").is_dir()]


def known_scenarios() -> list[str]:
    """Names of the scenarios found in :func:`scenario_dirs`."""
    return sorted({p.stem for d in scenario_dirs() for p in d.glob("*.yaml")})


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """A scenario YAML path as given, or the file of a named scenario such as ``rectangle``."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if path.is_file():
            return path
        raise ConfigError(f"scenario = {str(name_or_path)!r} is invalid: no such file")
    for directory in scenario_dirs():
        candidate = directory / f"{name_or_path}.yaml"
        if candidate.is_file():
            return candidate
    known = known_scenarios()
    where = ", ".join(str(d) for d in scenario_dirs()) or "no scenario folder found"
    raise ConfigError(f"scenario = {str(name_or_path)!r} is invalid: allowed a YAML path or one of "
                      f"{', '.join(known) if known else '(none)'} (searched {where})")


def resolve_data_path(path: str | Path, base_dir: Path | None = None) -> Path:
    """A data file (e.g. a CSV reference): absolute, relative to ``base_dir``, or in a config folder."""
    candidate = Path(path)
    if candidate.is_absolute() or candidate.exists():
        return candidate
    if base_dir is not None and (base_dir / candidate).exists():
        return base_dir / candidate
    for directory in config_dirs():
        for sub in (directory, directory / "scenarios"):
            if (sub / candidate).exists():
                return sub / candidate
    return base_dir / candidate if base_dir is not None else candidate


def load_yaml_mapping(path: Path, what: str) -> dict[str, Any]:
    """A YAML file's top-level mapping; a syntax error is one line with the file and the line number."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"{what} file {str(path)!r} is invalid: cannot read it ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{what} file {describe_yaml_error(path, exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{what} file {str(path)!r} is invalid: allowed a YAML mapping at the top level")
    return data


def describe_yaml_error(path: Path | str, exc: yaml.YAMLError) -> str:
    """``'<file>' line N, column M: <problem>`` for a YAML syntax error (lines 1-based)."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    where = f" line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{str(path)!r}{where}: invalid YAML ({problem})"
