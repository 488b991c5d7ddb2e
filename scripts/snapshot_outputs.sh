#!/bin/sh
# Refine every real file under ../shared/data with the default method and with savgol, into $1:
# run it before and after a change and `diff -r` the two folders to show the outputs are unchanged.
set -e
jarfix=${JARFIX:-jarfix}
out=${1:?usage: scripts/snapshot_outputs.sh OUTDIR}
data=$(dirname "$0")/../../shared/data
for method in jar savgol; do
  for d in bonn_posetrack18/dense bonn_posetrack18/sparse posetrack18_samples; do
    $jarfix posetrack "$data/$d" "$out/$method/$d" --method $method --quiet --jobs 1 || echo "exit $? on $d"
  done
  for d in penn_action/dev pose2sim_multi/gt pose2sim_multi/tracked; do
    $jarfix coco "$data/$d" "$out/$method/$d" --method $method --quiet --jobs 1 || echo "exit $? on $d"
  done
  for cam in 01 02 03 04; do
    $jarfix coco "$data/pose2sim_multi/detections/cam$cam.json" "$out/$method/detections/cam$cam.json" \
      --images "$data/pose2sim_multi/detections/cam${cam}_images.json" --method $method --quiet --jobs 1 || echo "exit $?"
  done
done
