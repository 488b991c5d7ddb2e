#!/usr/bin/env bash
# Reproduce the tables of docs/accuracy.md and docs/speed.md on ../shared/data (a few hours on 2 cores):
# the seed-0 tables are rewritten in docs/accuracy.md, the others are printed (and kept in the docs and
# model cards they come from).
#   bash scripts/reproduce_benchmarks.sh            # everything but retraining the shipped refiner
#   RETRAIN=1 bash scripts/reproduce_benchmarks.sh  # also retrain it (35 min; rewrites jarfix/weights)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
PEERS="none,savgol,median,gaussian,oneeuro,hampel,kalman,dlc,anipose,anipose_savgol"
DETECTOR_METHODS="jar,jar@accept_ratio=0.9+adaptive=0,jar:smooth,jar-smoothnet,jar@profile=detector,jar-smoothnet@profile=detector,jar@profile=detector+refiner_weights=refiner,$PEERS"
UNTUNED_SEEDS="0 3 4 7 8 9 20 21 22 23 24 25 26 27 28 29"

echo "## speed.md: reading and writing"; $PY scripts/bench_io.py
echo "## speed.md: the whole command against the JSON floor"; $PY scripts/bench_speed.py --repeat 5 --big-repeat 2
echo "## speed.md: the joint-angle model"; OMP_NUM_THREADS=1 $PY scripts/bench_angles.py
echo "## speed.md: a 10^9-frame gap"
OMP_NUM_THREADS=1 $PY scripts/bench_gap.py --methods jar savgol gaussian median hampel oneeuro kalman dlc anipose

if [ "${RETRAIN:-0}" = 1 ]; then
  echo "## model.md: refiner training and its figures"; $PY scripts/train.py --max-minutes 35 --threads 1
  echo "## model.md: the detector refiner"; $PY scripts/train.py --noise detector --init jarfix/weights/refiner.pt \
    --name refiner_detector --lr 1e-3 --max-minutes 25 --test-windows 5000 --threads 1
fi
echo "## model.md: the shipped refiner's figures"; $PY scripts/train.py --eval-only
echo "## model.md: compared architectures"; $PY scripts/compare_models.py --seconds 120 --smoothnet-out jarfix/weights

echo "## accuracy.md: every method at seed 0 on the annotation sets (rewritten in docs/accuracy.md)"
$PY scripts/bench.py --sets penn,bonn-dense,bonn-sparse --sections outliers,jitter --seed 0 \
  --methods "jar,jar@accept_ratio=0.9+adaptive=0,jar:smooth,jar-smoothnet,$PEERS" \
  --docs docs/accuracy.md --plot docs/figures/restore_vs_damage.png
echo "## accuracy.md: detector output, labelled protocol"
OMP_NUM_THREADS=1 $PY scripts/bench.py --methods jar@profile=detector --sets mocap,pose2sim --sections mocap,pose2sim --seed 0
echo "## accuracy.md: detector output, every method, earlier protocol"
for seed in 0 3 4; do
  OMP_NUM_THREADS=1 $PY scripts/bench.py --protocol old --sets mocap,pose2sim --seed "$seed" --methods "$DETECTOR_METHODS"
done
echo "## accuracy.md: the untuned seeds, pooled (JAR and its replacement given the true corrupted keypoints)"
pooled=$(mktemp -d)
for seed in $UNTUNED_SEEDS; do
  $PY scripts/bench.py --methods "jar,oracle:jar" --sets penn,bonn-dense,bonn-sparse --sections outliers --seed "$seed" \
    --markdown "$pooled/s$seed.md" | grep -E "^set=.*method=jar "
done
$PY scripts/pool_seeds.py "$pooled"/s*.md --method jar
$PY scripts/pool_seeds.py "$pooled"/s*.md --method oracle:jar
echo "## accuracy.md: the earlier protocol, seeds 0, 3 and 4"
for seed in 0 3 4; do
  $PY scripts/bench.py --protocol old --methods jar --sets penn,bonn-dense,bonn-sparse --sections outliers --seed "$seed" \
    | grep -E "^set=.*method=jar "
done

echo "## speed.md: large runs (resume, Dask engines, 1,000,000 poses)"
$PY scripts/bench_bulk.py resume
$PY scripts/bench_bulk.py speed --rounds 3
$PY scripts/make_bulk_folder.py /tmp/jarfix-1M && nice -n 5 $PY scripts/bench_bulk.py million --folder /tmp/jarfix-1M
