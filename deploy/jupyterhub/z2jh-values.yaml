# Zero to JupyterHub (the jupyterhub/jupyterhub Helm chart) for a class taking
# the labkit course. README.md beside this file explains each choice.
hub:
  config:
    JupyterHub:
      # Replace with your school's login (e.g. GenericOAuthenticator, LTI).
      authenticator_class: nativeauthenticator.NativeAuthenticator
    Authenticator:
      admin_users: [teacher]

singleuser:
  image:
    # Built from this repository by repo2docker (it reads binder/).
    name: registry.example.edu/labkit-course
    tag: "2026.1"
  defaultUrl: /lab/tree/work/labkit-course/notebooks/00_index.ipynb
  extraEnv:
    LABKIT_FAST: "0"
  cpu:
    limit: 1
    guarantee: 0.5
  memory:
    limit: 2G
    guarantee: 1G
  storage:
    type: dynamic
    capacity: 2Gi
    homeMountPath: /home/jovyan/work
  lifecycleHooks:
    postStart:
      exec:
        # The student's own copy of the course, kept across restarts, in the
        # edition named here: "class" (exercises only: no worked solutions in
        # the students' folders) or "self-study". Set "self-study" and
        # `helm upgrade` to release the solutions at each student's next start.
        command:
          - python
          - -c
          - >-
            from pathlib import Path; from labkit.course import copy_course;
            copy_course(Path("/home/jovyan/work/labkit-course"), edition="class")
  # Only the hub and the proxy may connect to a student's pod: no other
  # student's pod can reach a viewer's port (which has no login of its own).
  networkPolicy:
    enabled: true
  startTimeout: 300

prePuller:
  continuous:
    enabled: true  # image on every node before 50 students log in at once
  hook:
    enabled: true

cull:
  enabled: true
  timeout: 3600  # stop a student's server after an hour without activity
  every: 600

scheduling:
  userScheduler:
    enabled: true  # pack pods so idle nodes can be scaled down
