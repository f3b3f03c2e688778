#!/bin/bash
cd /work/main
while pgrep -f "runq.sh /tmp/queue1.txt" >/dev/null; do sleep 5; done
xargs -P 2 -L 1 bash -c 'cspr train $0 --seed $1 --out $2 --no-progress > $2.log 2>&1' < $1
