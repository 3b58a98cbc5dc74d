# Sourced by the evaluation scripts (after setting $bin, the binaries' directory; run from
# the repository root). One copy of each step they share.

# field FILE KEY.PATH prints one value of a `metriscope eval … --json` file (KEY.PATH: keys
# and list indices joined by dots).
field() {
  python3 -c "import json,sys,functools; print(functools.reduce(lambda d,k: d[int(k)] if isinstance(d,list) else d[k], sys.argv[2].split('.'), json.load(open(sys.argv[1]))))" "$@"
}

# map_score F.cloud.json registered|unregistered precision|recall|f_score prints one of
# the map's completeness scores at 2 mm (fuse_and_score's cloud JSON), or – when there
# is no cloud.
map_score() {
  if [ -f "$1" ]; then
    printf '%.3f' "$(field "$1" "completeness.$2.1.$3")"
  else
    printf '–'
  fi
}

# map_recall F.cloud.json prints the share of the seen surface within 2 mm of the map
# after the rigid ICP, or – when there is no cloud.
map_recall() {
  map_score "$1" registered recall
}

# scene_bag P STYLE SCENARIO SEED renders P.mcap (150 frames) unless it is there.
scene_bag() {
  [ -f "$1.mcap" ] || $bin/metriscope sim --scenario "$3" --style "$2" --seed "$4" \
    --frames 150 --out "$1.mcap" > /dev/null
}

# stable_surfels F.mcap prints how many stable surfels the last /surfel_cloud of a fusion
# bag holds (the final map), or 0 when it has none.
stable_surfels() {
  local ply
  ply=$(mktemp --suffix .ply)
  if $bin/metriscope export ply "$1" --out "$ply" > /dev/null 2>&1; then
    grep -a -m1 'element vertex' "$ply" | awk '{print $3}'
  else
    echo 0
  fi
  rm -f "$ply"
}

# teacher_graph P T [ARG…]: the teacher offline on the scene bag P.mcap, as shipped —
# mono_depth → rgbd_tracker → kinematics (P.rel/.trk/.kin.mcap, kept between runs: they
# depend on nothing below) → ddso_scale online with the time offset estimated (the params
# file, then the ARGs, e.g. `-p chain_link:=recent_mean`) → metric_depth mode:=teacher;
# writes T.scale.mcap and T.teacher.mcap.
teacher_graph() {
  local p=$1 t=$2
  shift 2
  [ -f "$p.rel.mcap" ] || $bin/mono_depth --input "$p.mcap" --output "$p.rel.mcap" 2> /dev/null
  [ -f "$p.trk.mcap" ] || $bin/rgbd_tracker --input "$p.mcap" --input "$p.rel.mcap" \
    --output "$p.trk.mcap" --ros-args --params-file launch_configs/rgbd_tracker.params.yaml 2> /dev/null
  [ -f "$p.kin.mcap" ] || $bin/kinematics --input "$p.mcap" --output "$p.kin.mcap" 2> /dev/null
  $bin/ddso_scale --input "$p.mcap" --input "$p.kin.mcap" --input "$p.trk.mcap" --input "$p.rel.mcap" \
    --output "$t.scale.mcap" --ros-args --params-file launch_configs/ddso_scale.params.yaml \
    -p estimate_time_offset:=true "$@" 2> /dev/null
  $bin/metric_depth --input "$p.rel.mcap" --input "$t.scale.mcap" --output "$t.teacher.mcap" \
    --ros-args -p mode:=teacher 2> /dev/null
}

# fuse_and_score P T SEP [ARG…]: surfel_fusion as shipped (the params file, then the ARGs,
# e.g. `-p depth_scale_prior:=0.05`) on P.mcap's images + T.teacher.mcap's
# /metric_depth + P.kin.mcap (map in the robot's base frame) → T.fusion.mcap; its poses
# against the truth (SE(3)) → T.fusion.poses.json; prints the cloud's RMSE before and
# after a rigid ICP, SEP between ("no stable surfels" and "–" when there is no cloud);
# T.fusion.cloud.json has the map's precision and recall at 1 and 2 mm (`map_recall`).
fuse_and_score() {
  local p=$1 f=$2.fusion sep=$3 t=$2
  shift 3
  $bin/surfel_fusion --input "$p.mcap" --input "$t.teacher.mcap" --input "$p.kin.mcap" \
    --output "$f.mcap" --ros-args --params-file launch_configs/surfel_fusion.params.yaml \
    -p map_origin:=kinematics "$@" 2> /dev/null
  $bin/metriscope eval poses "$f.mcap" "$p.mcap" --pred-topic /fusion/pose --align se3 \
    --json "$f.poses.json" > /dev/null
  rm -f "$f.cloud.json"
  if $bin/metriscope eval cloud "$f.mcap" "$p.surface.ply" --seen "$p.mcap" \
    --json "$f.cloud.json" > /dev/null 2>&1; then
    printf "%.3f$sep%.3f" "$(field "$f.cloud.json" unregistered_rmse_mm)" \
      "$(field "$f.cloud.json" registered_rmse_mm)"
  else
    printf '%s' "no stable surfels$sep–"
  fi
}
