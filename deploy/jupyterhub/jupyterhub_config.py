"""JupyterHub for a class taking the labkit course, on one server.

Run it from a Python environment that has labkit installed (the same one the
students' servers use with the local spawners below)::

    python -m pip install "labkit[hub] @ git+<this repository>"   # or: pip install -e ".[hub]"
    npm install configurable-http-proxy                              # or the repo's package.json
    jupyterhub -f deploy/jupyterhub/jupyterhub_config.py

What every student gets (README.md beside this file says why and how much):

* the course, copied into ``~/labkit-course`` and updated at each start where
  they have not changed it (their edits survive restarts;
  ``labkit.course.copy_course``), in the edition ``LABKIT_HUB_EDITION`` names:
  ``class`` (notebooks and exercises only) or ``self-study`` (worked solutions
  too); switching a class hub to ``self-study`` releases the solutions at
  each student's next start;
* JupyterLab opening the course index, and the live 3-D viewer served through
  ``jupyter-server-proxy`` at ``/user/<name>/proxy/<port>/`` behind their login;
* fast mode off (full-length runs), one core and 2 GiB of memory each where the
  spawner enforces limits.

Settings read from the environment, so one file serves a class and the tests:

``LABKIT_HUB_SPAWNER``
    ``docker`` (one container per student, the isolating default when
    ``dockerspawner`` is installed), ``systemd`` (one systemd unit per
    student's Unix account, limits enforced) or ``local`` (plain processes,
    no isolation and no limits; a one-person or test hub).
``LABKIT_HUB_EDITION``
    Required: ``class`` (a graded class: no worked solutions, rubrics or
    references in the students' folders) or ``self-study``.
``LABKIT_HUB_IMAGE``
    The image DockerSpawner starts (built from this repository with
    ``repo2docker``, which reads ``binder/``).
"""

# ruff: noqa: F821 - ``c`` and ``get_config`` are given by JupyterHub's config loader.

import importlib.util
import os
from pathlib import Path

c = get_config()

# -- students' servers ----------------------------------------------------------

#: The student's copy of the notebooks (kept across restarts), from their home.
COURSE = "labkit-course"
COPY_COURSE = (
    "from pathlib import Path; from labkit.course import copy_course; "
    'copy_course(Path("{target}"), edition="{edition}")'
)
#: Which edition every student gets (labkit.course.EDITIONS); never guessed.
EDITION = os.environ.get("LABKIT_HUB_EDITION", "").strip().lower()
if EDITION not in ("class", "self-study"):
    raise ValueError(
        f"LABKIT_HUB_EDITION={EDITION!r}: set it to 'class' (exercises only; release the "
        f"solutions later by setting 'self-study') or 'self-study' (worked solutions included)"
    )
c.Spawner.default_url = f"/lab/tree/{COURSE}/notebooks/00_index.ipynb"
c.Spawner.environment = {
    "LABKIT_FAST": "0",  # the full-length runs; LABKIT_FAST=1 for short ones
    # The viewer needs no address of its own: behind the hub the notebook shows
    # it through jupyter-server-proxy (labkit.viewer.embed, mode "proxy").
}
# Per-student limits, enforced by the docker, systemd and Kubernetes spawners
# (not by the local one). One core runs a lab in real time; the MPC lab plans
# on a second thread when it may use two.
c.Spawner.cpu_limit = 1.0
c.Spawner.mem_limit = "2G"
c.Spawner.mem_guarantee = "1G"
# A student's server that has been idle this long is stopped (needs the
# jupyterhub-idle-culler service, see README.md); JupyterLab's own timeout:
c.Spawner.args = ["--ServerApp.shutdown_no_activity_timeout=3600"]
c.Spawner.http_timeout = 120  # the first start of a kernel with MuJoCo is slow on a busy host

spawner = os.environ.get("LABKIT_HUB_SPAWNER", "").strip().lower()
if not spawner:
    spawner = "docker" if importlib.util.find_spec("dockerspawner") else "local"

if spawner == "docker":
    # One container per student: ports, files and processes are theirs alone.
    c.JupyterHub.spawner_class = "dockerspawner.DockerSpawner"
    c.DockerSpawner.image = os.environ.get("LABKIT_HUB_IMAGE", "labkit-course:latest")
    c.DockerSpawner.remove = True
    c.DockerSpawner.notebook_dir = "/home/jovyan"
    c.DockerSpawner.volumes = {"labkit-{username}": "/home/jovyan/work"}
    c.Spawner.default_url = f"/lab/tree/work/{COURSE}/00_index.ipynb"
    target = f"/home/jovyan/work/{COURSE}"
    c.DockerSpawner.post_start_cmd = (
        f"python -c '{COPY_COURSE.format(target=target, edition=EDITION)}'"
    )
    c.JupyterHub.hub_ip = "0.0.0.0"  # containers reach the hub over the docker network
elif spawner in ("systemd", "local"):
    if spawner == "systemd":
        # One systemd unit per Unix account: memory and CPU limits, private /tmp.
        c.JupyterHub.spawner_class = "systemdspawner.SystemdSpawner"
        c.SystemdSpawner.isolate_tmp = True
        c.SystemdSpawner.isolate_devices = True
    else:
        # Plain processes on this host: no isolation, no limits (see README.md).
        c.JupyterHub.spawner_class = "jupyterhub.spawner.LocalProcessSpawner"

    def give_the_course(spawner) -> None:
        """Copy or update the course in the student's home (their changed files are kept)."""
        from labkit.course import copy_course

        home = getattr(spawner, "home_dir", None) or os.path.expanduser(f"~{spawner.user.name}")
        target = Path(home) / COURSE
        if not copy_course(target, edition=EDITION) or os.geteuid() != 0:
            return
        import pwd

        try:
            pw = pwd.getpwnam(spawner.user.name)
        except KeyError:  # a hub user without a Unix account (the tests' hub)
            return
        for path in [target, *target.rglob("*")]:  # the hub runs as root: hand them over
            os.chown(path, pw.pw_uid, pw.pw_gid)

    c.Spawner.pre_spawn_hook = give_the_course
    # The students' JupyterLab runs in this environment: labkit's Jupyter config
    # turns off the announcements plugin (no news prompt), as `labkit course` does.
    from labkit.course import JUPYTER_CONFIG

    c.Spawner.environment["JUPYTER_CONFIG_PATH"] = str(JUPYTER_CONFIG)
else:
    raise ValueError(f"LABKIT_HUB_SPAWNER={spawner!r}: use docker, systemd or local")

# -- the hub --------------------------------------------------------------------

c.JupyterHub.bind_url = os.environ.get("LABKIT_HUB_URL", "http://127.0.0.1:8000")
# Who may log in: replace with the school's login (OAuthenticator, LTI, ...).
# NativeAuthenticator lets students sign up and the teacher approve them.
c.JupyterHub.authenticator_class = os.environ.get("LABKIT_HUB_AUTH", "pam")
c.Authenticator.admin_users = set(filter(None, os.environ.get("LABKIT_HUB_ADMINS", "").split(",")))
