#!/usr/bin/env bash
# The scenario sets the shipped JPDS-NN was trained and validated on (deterministic: same seeds,
# same bytes). About 6 minutes on 2 cores; writes runs/train-data/.
set -euo pipefail
cd "$(dirname "$0")/.."
F=.venv/bin/farmroute
D=runs/train-data
$F generate --out $D/val --count 64 --seed 9101 --plots 1-6 --vehicles 1-6 --depot shared --force
$F generate --out $D/val-real --count 32 --seed 9102 --plots 1-6 --vehicles 1-6 --source real --force
$F generate --out $D/train-shared --count 3000 --seed 9001 --plots 1-6 --vehicles 1-6 --depot shared --force
$F generate --out $D/train-pv --count 800 --seed 9002 --plots 1-6 --vehicles 1-6 --depot per-vehicle --force
$F generate --out $D/train-real --count 600 --seed 9003 --plots 1-6 --vehicles 1-6 --source real --force
# then, e.g.:
#   nohup $F train -o all --data $D/train-shared --data $D/train-pv --data $D/train-real \
#     --val $D/val --val $D/val-real --hours 1.6 --out runs/train-all --seed 1 &

# The sets and teacher plans jpds-time.pt was fine-tuned on (headland rounds, issue 16); about
# 30 minutes on 2 cores (the plans: ls 1 s each, time objective):
#   D=runs/hl; P=.venv/bin/python
#   $F generate --out $D/val --count 48 --seed 9301 --plots 1-6 --vehicles 1-6 --headland-rounds last --force
#   $F generate --out $D/val-skip --count 32 --seed 9402 --plots 1-6 --vehicles 1-6 --force
#   $F generate --out $D/train-shared --count 700 --seed 9201 --plots 1-6 --vehicles 1-6 --headland-rounds last --force
#   $F generate --out $D/train-real --count 250 --seed 9203 --plots 1-6 --vehicles 1-6 --source real --headland-rounds last --force
#   $F generate --out $D/skip-shared --count 300 --seed 9401 --plots 1-6 --vehicles 1-6 --force
#   $P benchmarks/imitate.py plans --data $D/train-shared --data $D/train-real -o time --seconds 1 --out $D/plans-time.jsonl
#   $P benchmarks/imitate.py plans --data $D/skip-shared -o time --seconds 1 --out $D/plans-time-skip.jsonl
#   $P benchmarks/imitate.py train --plans $D/plans-time.jsonl --plans $D/plans-time-skip.jsonl \
#     --data $D/train-shared --data $D/train-real --data $D/skip-shared --val $D/val --val $D/val-skip \
#     -o time --init models/jpds.pt --minutes 35 --lr 2e-4 --every-s 240 --out $D/ft-time

# The sets and teacher plans of the tank fine-tunes (issue 17; none shipped, models/README.md,
# "Tanks and shifts: fine-tune experiments"); about 15 minutes on 2 cores:
#   D=runs/tk; P=.venv/bin/python
#   $F generate --out $D/val-apply --count 32 --seed 9601 --plots 1-6 --vehicles 1-6 --capacity apply --headland-rounds last --force
#   $F generate --out $D/val-collect --count 16 --seed 9602 --plots 1-6 --vehicles 1-6 --capacity collect --force
#   $F generate --out $D/train-apply --count 260 --seed 9501 --plots 1-6 --vehicles 1-6 --capacity apply --headland-rounds last --force
#   $F generate --out $D/train-collect --count 140 --seed 9502 --plots 1-6 --vehicles 1-6 --capacity collect --force
#   for o in distance time fuel; do
#     $P benchmarks/imitate.py plans --data $D/train-apply --data $D/train-collect -o $o --seconds 1 --out $D/plans-$o.jsonl
#   done
#   $P benchmarks/imitate.py train --plans $D/plans-distance.jsonl --data $D/train-apply --data $D/train-collect \
#     --val $D/val-apply --val $D/val-collect -o distance --init models/jpds-distance.pt --resource-context \
#     --name jpds-tanks-distance --minutes 14 --lr 1e-4 --every-s 120 --out $D/ft-tanks-distance
