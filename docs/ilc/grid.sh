#!/usr/bin/env bash
# The learning-law study of docs/ilc.md: each run a `cspr learn-ilc` log in docs/ilc/grid/ (python docs/ilc/grid_table.py makes the table).
cd "$(dirname "$0")/../.."
run() { name=$1; shift; cspr learn-ilc "$@" --iterations 32 --batch 4 --validation-plants 6 --validate-every 8 --json > docs/ilc/grid/$name.log 2>&1; }
run combined_p_g0.25_l3_s3 combined --gain 0.25 --lead 3 --smoothing 3
run combined_no_g0.5_w0.1 combined --law norm_optimal --gain 0.5 --weight 0.1 --smoothing 3 --identify-plants 6
run combined_p_g0.5_l3_s3 combined --gain 0.5 --lead 3 --smoothing 3
run combined_p_g0.25_l5_s3 combined --gain 0.25 --lead 5 --smoothing 3
run combined_p_g0.25_l3_s6 combined --gain 0.25 --lead 3 --smoothing 6
run combined20_p_g0.25_l3_s3 combined --set action_scale_mm=20 --gain 0.25 --lead 3 --smoothing 3
run combined20_no_g0.5_w0.1 combined --set action_scale_mm=20 --law norm_optimal --gain 0.5 --weight 0.1 --smoothing 3 --identify-plants 6
run ellipse_p_g0.25_l3_s3 ellipse --gain 0.25 --lead 3 --smoothing 3
run ellipse_no_g0.5_w0.1 ellipse --law norm_optimal --gain 0.5 --weight 0.1 --smoothing 3 --identify-plants 6
# second round, after the first (Q 6 beat Q 3 on training plants; gain 0.5 and 20 mm at Q 3 diverged)
run combined_p_g0.25_l3_s10 combined --gain 0.25 --lead 3 --smoothing 10
run combined_p_g0.25_l2_s6 combined --gain 0.25 --lead 2 --smoothing 6
run combined_p_g0.25_l4_s6 combined --gain 0.25 --lead 4 --smoothing 6
run combined_no_g1_w0.01_s6 combined --law norm_optimal --gain 1.0 --weight 0.01 --smoothing 6 --identify-plants 6
run combined20_p_g0.25_l3_s6 combined --set action_scale_mm=20 --gain 0.25 --lead 3 --smoothing 6
run combined20_p_g0.25_l3_s10 combined --set action_scale_mm=20 --gain 0.25 --lead 3 --smoothing 10
run combined20_p_g0.15_l3_s6 combined --set action_scale_mm=20 --gain 0.15 --lead 3 --smoothing 6
# third round: the mean of the last 16 tables (the batches' plant-own parts averaged out)
run combined_p_g0.25_l3_s6_avg16 combined --gain 0.25 --lead 3 --smoothing 6 --average 16
run combined20_p_g0.25_l3_s6_avg16 combined --set action_scale_mm=20 --gain 0.25 --lead 3 --smoothing 6 --average 16
run ellipse_p_g0.25_l3_s6 ellipse --gain 0.25 --lead 3 --smoothing 6
run ellipse20_p_g0.25_l3_s6 ellipse --set action_scale_mm=20 --gain 0.25 --lead 3 --smoothing 6
# fourth round: the norm-optimal law again, its identification plants drawn apart (the batches paired with p_type's)
run combined_no_g1_w0.01_s6 combined --law norm_optimal --gain 1.0 --weight 0.01 --smoothing 6 --identify-plants 6
run combined20_no_g1_w0.01_s6 combined --set action_scale_mm=20 --law norm_optimal --gain 1.0 --weight 0.01 --smoothing 6 --identify-plants 6
