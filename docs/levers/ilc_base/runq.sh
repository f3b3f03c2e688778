#!/bin/bash
# runq.sh QUEUEFILE: each line "CONFIG SEED", two at a time
cd /work/main
while pgrep -f "cspr train docs/levers/ilc_base/combined_v1_rs02_ps" >/dev/null; do sleep 5; done
xargs -P 2 -L 1 bash -c 'cspr train docs/levers/ilc_base/$0.yaml --seed $1 --out runs/ilc30_$0_s$1 --no-progress > runs/ilc30_$0_s$1.log 2>&1' < $1
