"""Build the baxter_core_msgs test fixture once and tell tests how to import it.

The real Baxter speaks baxter_core_msgs, which is not on PyPI. Tests that
exercise that path build the small copy in test/fixtures/baxter_core_msgs with
colcon (about 10 s) into a cache under the repo, keyed by the fixture's
content and the ROS wheels installed, so later runs reuse it.

The built libraries are found only through LD_LIBRARY_PATH, which the dynamic
loader reads at process start: use the returned environment for a
*subprocess*, never by changing os.environ of the running test.
"""
from __future__ import annotations

import fcntl
import functools
import hashlib
import importlib.metadata
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Dict, Mapping, Optional

TEST_DIR = Path(__file__).resolve().parent
REPO_ROOT = TEST_DIR.parent
FIXTURE_DIR = TEST_DIR / 'fixtures' / 'baxter_core_msgs'
CACHE_ROOT = REPO_ROOT / '.cache' / 'baxter_core_msgs'
BUILD_TIMEOUT_S = 600
_DONE_STAMP = '.complete'


def _python_tag() -> str:
    return f'python{sys.version_info.major}.{sys.version_info.minor}'


def fixture_key() -> str:
    """Hash of everything the build output depends on.

    The fixture sources, the interpreter, and the versions of the ROS wheels
    (the generated code links against their libraries): a change in any of
    them must trigger a rebuild rather than reuse a stale, mismatched build.
    """
    digest = hashlib.sha256()
    for path in sorted(p for p in FIXTURE_DIR.rglob('*') if p.is_file()):
        digest.update(str(path.relative_to(FIXTURE_DIR)).encode())
        digest.update(b'\0')
        digest.update(path.read_bytes())
        digest.update(b'\0')
    digest.update(os.path.realpath(sys.prefix).encode())
    digest.update(sys.version.encode())
    ros_versions = sorted(
        f'{dist.metadata["Name"]}=={dist.version}'
        for dist in importlib.metadata.distributions()
        if (dist.metadata['Name'] or '').lower().startswith(('ros-', 'cmake')))
    digest.update('\n'.join(ros_versions).encode())
    return digest.hexdigest()[:16]


def _colcon_executable() -> str:
    """colcon from this interpreter's environment, so it builds with this Python."""
    candidate = Path(sys.executable).parent / 'colcon'  # not resolved: keep the venv's bin
    if candidate.exists():
        return str(candidate)
    found = shutil.which('colcon')
    if found is None:
        raise RuntimeError('colcon not found; install requirements.txt (scripts/quickstart)')
    return found


def _build(target: Path) -> None:
    """Run colcon for the fixture into target/{build,install,log}."""
    if target.exists():
        shutil.rmtree(target)  # a half-finished earlier build
    target.mkdir(parents=True)
    env = dict(os.environ)
    # The ROS wheels install their CMake configs and ament index into the
    # venv prefix itself; without these cmake reports "No
    # 'rosidl_typesupport_c' found". Overriding (not prepending) keeps a
    # system ROS under /opt/ros from leaking into the build.
    env['AMENT_PREFIX_PATH'] = sys.prefix
    env['CMAKE_PREFIX_PATH'] = sys.prefix
    env['COLCON_HOME'] = str(target / 'colcon_home')  # ignore a user's colcon defaults
    env.pop('PYTHONPATH', None)
    cmd = [
        _colcon_executable(), '--log-base', str(target / 'log'),
        'build',
        '--base-paths', str(FIXTURE_DIR),
        '--build-base', str(target / 'build'),
        '--install-base', str(target / 'install'),
        '--merge-install',
        '--event-handlers', 'desktop_notification-',
        '--cmake-args',
        f'-DPython3_EXECUTABLE={sys.executable}',
        '-DBUILD_TESTING=OFF',
    ]
    log_path = target / 'colcon_output.txt'
    with open(log_path, 'w') as log:
        result = subprocess.run(
            cmd, cwd=target, env=env, stdout=log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, timeout=BUILD_TIMEOUT_S, check=False)
    if result.returncode != 0:
        tail = log_path.read_text(errors='replace')[-4000:]
        raise RuntimeError(
            f'colcon build of baxter_core_msgs failed (rc={result.returncode}), '
            f'full log in {log_path}:\n{tail}')
    (target / _DONE_STAMP).write_text(' '.join(cmd) + '\n')


def _prepend(entries: list, current: Optional[str]) -> str:
    parts = [str(e) for e in entries]
    parts += [p for p in (current or '').split(os.pathsep) if p and p not in parts]
    return os.pathsep.join(parts)


@functools.lru_cache(maxsize=None)
def fixture_install_dir() -> Path:
    """Build (or reuse) the fixture and return its merged install prefix.

    A file lock serialises concurrent pytest runs sharing the repo; the stamp
    is written last, so an interrupted build is never taken as finished.
    """
    CACHE_ROOT.mkdir(parents=True, exist_ok=True)
    # Never let colcon (run anywhere above this folder) pick up cached builds.
    (CACHE_ROOT.parent / 'COLCON_IGNORE').touch()
    key = fixture_key()
    target = CACHE_ROOT / key
    with open(CACHE_ROOT / '.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (target / _DONE_STAMP).exists():
            _build(target)
            for stale in CACHE_ROOT.iterdir():
                if stale.is_dir() and stale.name != key:
                    shutil.rmtree(stale, ignore_errors=True)
    return target / 'install'


def build_baxter_core_msgs(base_env: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
    """Return the variables to ``update`` a subprocess env with to import baxter_core_msgs.

    The values already include base_env's own entries (default: os.environ)
    after the fixture's, so ``{**env, **build_baxter_core_msgs(env)}`` is
    complete. This interpreter's prefix/lib stays on LD_LIBRARY_PATH: the ROS
    wheels' bootstrapper adds it only once per process tree.
    """
    base = os.environ if base_env is None else base_env
    install = fixture_install_dir()
    site = install / 'lib' / _python_tag() / 'site-packages'
    return {
        'PYTHONPATH': _prepend([site], base.get('PYTHONPATH')),
        'LD_LIBRARY_PATH': _prepend(
            [install / 'lib', Path(sys.prefix) / 'lib'], base.get('LD_LIBRARY_PATH')),
        'AMENT_PREFIX_PATH': _prepend(
            [install, sys.prefix], base.get('AMENT_PREFIX_PATH')),
    }
