# Grade a class as N shards on GitHub Actions: a matrix job per shard, then one job that merges.
# Put the submissions in the repository (or fetch them in a step) under submissions/.
name: Grade the class
"on": workflow_dispatch
jobs:
  shard:
    runs-on: ubuntu-latest
    strategy:
      matrix:
        shard: [1, 2, 3, 4]
    env:
      SHARDS: 4
      SEED: 20261222
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - run: sudo apt-get update -q && sudo apt-get install -y -q bubblewrap
      - run: python -m pip install -q "${{ vars.LABKIT_SPEC || 'labkit' }}"
      - name: Grade one shard
        run: sudo "$(command -v python)" -m labkit grade submissions --seed "$SEED" --shard "${{ matrix.shard }}/$SHARDS" --csv "out/shard-${{ matrix.shard }}.csv"
      - uses: actions/upload-artifact@v4
        with:
          name: shard-${{ matrix.shard }}
          path: out/
  merge:
    needs: shard
    runs-on: ubuntu-latest
    steps:
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - run: python -m pip install -q "${{ vars.LABKIT_SPEC || 'labkit' }}"
      - uses: actions/download-artifact@v4
        with:
          path: shards/
      - run: labkit grade merge shards/*/shard-*.csv --csv grades.csv
      - uses: actions/upload-artifact@v4
        with:
          name: gradebook
          path: grades.csv
