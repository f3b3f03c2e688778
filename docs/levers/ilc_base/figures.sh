#!/bin/bash
# Issue 30's figures, after the runs of runs.txt: the lever tables, the three-seed table (which
# picks the seed to ship), the shipped agents on 50 test plants, their robustness rows, error
# anatomy, per-plant margins and the trials curves. Two processes at a time on this 2-core machine.
#   bash docs/levers/ilc_base/figures.sh            (from the repository's root)
set -euo pipefail
D=docs/levers/ilc_base
python docs/levers/lever_table.py --against ilc --leaves --plants 20 --out $D/lever_table_combined \
  "the recipe's pilot: residual_scale 1, position_scale_mm 15 (1,500 s)=runs/combined_v1_ilc" \
  "residual_scale 1, position_scale_mm 4=runs/ilc30_combined_v1_rs1_ps4_s0" \
  "residual_scale 0.2, position_scale_mm 15=runs/ilc30_combined_rs02_ps15_s0" \
  "residual_scale 0.2, position_scale_mm 4=runs/ilc30_combined_rs02_ps4_s0,runs/ilc30_combined_v1_rs02_ps4_s1" \
  "residual_scale 0.2, position_scale_mm 4, observe_last_period=runs/ilc30_combined_v1_rs02_ps4_last_s0,runs/ilc30_combined_v1_rs02_ps4_last_s1" \
  "configs/combined_ilc.yaml (1,500 s)=runs/combined_ilc_s0,runs/combined_ilc_s1,runs/combined_ilc_s2"
python docs/levers/lever_table.py --against ilc --leaves --plants 20 --out $D/lever_table_ellipse \
  "the recipe's pilot: residual_scale 1, position_scale_mm 5 (1,500 s)=runs/ellipse_ilc" \
  "residual_scale 1, position_scale_mm 5=runs/ilc30_ellipse_rs1_ps5_s0" \
  "residual_scale 0.3, position_scale_mm 3=runs/ilc30_ellipse_rs03_ps3_s0" \
  "configs/ellipse_ilc.yaml (1,500 s)=runs/ellipse_ilc_s0,runs/ellipse_ilc_s1,runs/ellipse_ilc_s2"
python $D/seeds.py
for name in combined_ilc ellipse_ilc; do
  seed=$(python -c "import json; print(json.load(open('$D/seeds.json'))['$name']['shipped_seed'])")
  cspr ship runs/${name}_s$seed agents/$name
done
cspr evaluate agents/combined_ilc --write-report > $D/evaluate_combined_ilc.txt &
cspr evaluate agents/ellipse_ilc --write-report > $D/evaluate_ellipse_ilc.txt
wait
ROWS="--vary EA=250:350,0.6 --vary kd=6 --vary action_delay_steps=1,2 --vary noise_scale=10 --vary winding_scale=2 --episodes 10"
cspr robustness agents/combined_ilc $ROWS --out $D/robustness_combined_ilc.json > $D/robustness_combined_ilc.txt &
cspr robustness agents/ellipse_ilc $ROWS --out $D/robustness_ellipse_ilc.json > $D/robustness_ellipse_ilc.txt
wait
python docs/levers/error_anatomy.py --agent agents/combined_ilc > $D/error_anatomy_combined_ilc.txt &
python docs/levers/error_anatomy.py --agent agents/ellipse_ilc > $D/error_anatomy_ellipse_ilc.txt
wait
for name in combined_ilc ellipse_ilc; do python $D/per_plant.py agents/$name; done > $D/per_plant.txt
python docs/ilc/trials.py > /dev/null
