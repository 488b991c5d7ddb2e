#!/usr/bin/env bash
# Reproduce every table of docs/BENCHMARKS.md on ../shared/data (about 2 hours on 2 cores):
# the harness tables are rewritten in docs/BENCHMARKS.md, the others are printed (and kept in the
# docs and model cards they come from).
#   bash scripts/reproduce_benchmarks.sh            # everything but retraining the shipped refiner
#   RETRAIN=1 bash scripts/reproduce_benchmarks.sh  # also retrain it (35 min; rewrites jarfix/weights)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
DETECTOR_METHODS="jar,jar@accept_ratio=0.9+adaptive=0,jar:smooth,jar-smoothnet,jar@profile=detector,jar-smoothnet@profile=detector,jar@profile=detector+refiner_weights=refiner,none,savgol,median,gaussian,oneeuro,hampel,kalman,dlc,anipose,anipose_savgol"
echo "## reading and writing"; $PY scripts/bench_io.py
echo "## the whole command against the JSON floor"; $PY scripts/bench_speed.py
echo "## joint-angle model"; OMP_NUM_THREADS=1 $PY scripts/bench_angles.py
if [ "${RETRAIN:-0}" = 1 ]; then
  echo "## refiner training and its figures"; $PY scripts/train.py --max-minutes 35 --threads 1  # hidden 32 / 2 heads, the defaults
  echo "## the detector refiner"; $PY scripts/train.py --noise detector --init jarfix/weights/refiner.pt \
    --name refiner_detector --lr 1e-3 --max-minutes 25 --test-windows 5000 --threads 1
fi
echo "## ten-model comparison"; $PY scripts/compare_models.py --seconds 120 --smoothnet-out jarfix/weights
echo "## harness (the earlier corruption protocol)"; $PY scripts/bench.py --protocol old --sets penn,bonn-dense,bonn-sparse,mocap --speed --docs docs/BENCHMARKS.md --plot docs/figures/restore_vs_damage.png \
  --methods "jar,jar@accept_ratio=0.9+adaptive=0,jar:smooth,jar-smoothnet,none,savgol,median,gaussian,oneeuro,hampel,kalman,dlc,anipose,anipose_savgol"
echo "## detector output (motion capture, pose2sim_multi; the earlier corruption protocol)"; OMP_NUM_THREADS=1 $PY scripts/bench.py --protocol old --sets mocap,pose2sim \
  --methods "$DETECTOR_METHODS"
echo "## errors that persist (issue 13): the labelled protocol, seeds 0, 3 and 4"
$PY scripts/bench.py --sets penn,bonn-dense,bonn-sparse --sections outliers \
  --methods "jar,none,savgol,median,gaussian,oneeuro,hampel,kalman,dlc,anipose,anipose_savgol"
for seed in 3 4; do
  $PY scripts/bench.py --sets penn,bonn-dense,bonn-sparse --sections outliers --seed "$seed" \
    --methods "jar,median,dlc,anipose,anipose_savgol"
done
echo "## six seeds not tuned on, pooled (issue 13)"
pooled=$(mktemp -d)
for seed in 0 3 4 7 8 9; do  # jar@min_poses=8: before the tenth round (docs/PIPELINE.md)
  $PY scripts/bench.py --methods "jar,jar@min_poses=8" --sets penn,bonn-dense,bonn-sparse --sections outliers --seed "$seed" \
    --markdown "$pooled/s$seed.md" > /dev/null
done
$PY scripts/pool_seeds.py "$pooled"/s{0,3,4,7,8,9}.md
$PY scripts/pool_seeds.py "$pooled"/s{0,3,4,7,8,9}.md --method jar@min_poses=8
echo "## sixteen seeds not tuned on, pooled (issue 13, twelfth round): the six and 20-29, JAR and its replacement given the true mask"
for seed in 20 21 22 23 24 25 26 27 28 29; do
  $PY scripts/bench.py --methods "jar,oracle:jar" --sets penn,bonn-dense,bonn-sparse --sections outliers --seed "$seed" \
    --markdown "$pooled/s$seed.md" > /dev/null
done
for seed in 0 3 4 7 8 9; do
  $PY scripts/bench.py --methods "oracle:jar" --sets penn,bonn-dense,bonn-sparse --sections outliers --seed "$seed" \
    --markdown "$pooled/oracle_s$seed.md" > /dev/null
done
$PY scripts/pool_seeds.py "$pooled"/s{0,3,4,7,8,9,20,21,22,23,24,25,26,27,28,29}.md
$PY scripts/pool_seeds.py "$pooled"/s2?.md "$pooled"/oracle_s{0,3,4,7,8,9}.md --method oracle:jar
echo "## why corrupted frames at track ends are missed (issue 13, tuning seeds and seeds 5, 6)"
for set in penn bonn-dense bonn-sparse; do $PY scripts/analyse_track_ends.py --set "$set" --seeds 1,2,5,6; done
echo "## Bonn sparse on ten development seeds (issue 13, eighth round): pooled, and every miss by kind, position and why"
dev=$(mktemp -d)
for seed in 10 11 12 13 14 15 16 17 18 19; do
  $PY scripts/bench.py --methods jar --sets bonn-sparse --sections outliers --seed "$seed" --markdown "$dev/s$seed.md" > /dev/null
done
$PY scripts/pool_seeds.py "$dev"/s1{0,1,2,3,4,5,6,7,8,9}.md
$PY scripts/analyse_misses.py --set bonn-sparse --seeds 10,11,12,13,14,15,16,17,18,19
echo "## the earlier protocol on every seed (issue 13; the code before it: the same from a checkout of c2fbc57)"
for seed in 0 1 2 3 4; do
  $PY scripts/bench.py --protocol old --methods jar --sets penn,bonn-dense,bonn-sparse --sections outliers --seed "$seed" \
    | grep -E "^set=.*method=jar "
done
echo "## the skeleton placement (issue 13): before/after and JAR's replacement given the true mask, seeds 0, 3 and 4"
for seed in 0 3 4; do
  $PY scripts/bench.py --sets penn,bonn-dense,bonn-sparse --sections outliers --seed "$seed" \
    --methods "jar@skeleton_gap=0,jar,oracle:jar@skeleton_gap=0,oracle:jar"
done
$PY scripts/bench.py --protocol old --sets penn,bonn-dense,bonn-sparse --sections outliers,jitter --seed 0 \
  --methods "jar@skeleton_gap=0,jar"
echo "## other corruption seeds (the seeds table, the earlier protocol)"
for seed in 1 2 3 4; do
  $PY scripts/bench.py --protocol old --sets penn,bonn-dense,bonn-sparse --sections outliers --seed "$seed" \
    --methods "jar,anipose_savgol" | grep -E "^set=.*method=(jar|anipose_savgol|oracle) "
done
echo "## bulk runs (resume, Dask engines, 1,000,000 poses)"
$PY scripts/bench_bulk.py resume
$PY scripts/bench_bulk.py speed --rounds 3
$PY scripts/make_bulk_folder.py /tmp/jarfix-1M && nice -n 5 $PY scripts/bench_bulk.py million --folder /tmp/jarfix-1M
