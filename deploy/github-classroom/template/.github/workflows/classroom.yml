# GitHub Classroom autograding for one labkit exercise (see deploy/github-classroom/README.md).
# On each push the grader runs the hidden checks on the student's notebook, in its sandbox,
# and the reporter hands the points (one test per check) to GitHub Classroom.
name: Autograding Tests
"on":
  - push
  - workflow_dispatch
  - repository_dispatch
permissions:
  checks: write
  actions: read
  contents: read
jobs:
  run-autograding-tests:
    runs-on: ubuntu-latest
    if: github.actor != 'github-classroom[bot]'
    env:
      # The assignment's exercise id (the notebook in this repository is its handout).
      EXERCISE: ex05
    steps:
      - name: Checkout code
        uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install the grader
        env:
          # A pip requirement for labkit, e.g. a release or your course repository.
          LABKIT_SPEC: ${{ vars.LABKIT_SPEC || 'labkit' }}
        run: |
          sudo apt-get update -q
          sudo apt-get install -y -q bubblewrap
          python -m pip install -q "$LABKIT_SPEC"
      - name: Grade
        id: labkit
        # As root, the sandbox needs no unprivileged user namespaces (Ubuntu 24.04 restricts them).
        run: |
          sudo --preserve-env=GITHUB_OUTPUT,EXERCISE "$(command -v python)" -m labkit grade . --exercise "$EXERCISE" --github-classroom --csv "$RUNNER_TEMP/grades/grades.csv"
      - name: Autograding Reporter
        if: always()
        uses: education/autograding-grading-reporter@v1
        env:
          LABKIT_RESULTS: ${{ steps.labkit.outputs.result }}
        with:
          runners: labkit
