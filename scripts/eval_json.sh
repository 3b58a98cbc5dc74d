# Sourced by the evaluation scripts: field FILE KEY.PATH prints one value of a
# `metriscope eval … --json` file (KEY.PATH: keys joined by dots).
field() {
  python3 -c "import json,sys,functools; print(functools.reduce(lambda d,k: d[k], sys.argv[2].split('.'), json.load(open(sys.argv[1]))))" "$@"
}
