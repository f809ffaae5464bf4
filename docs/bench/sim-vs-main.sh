#!/bin/sh
# bench sim of this checkout beside another checkout's (today's main), alternating, in one run:
#   docs/bench/sim-vs-main.sh /work/main/.venv/bin/stickslip .venv/bin/stickslip 3 > out.jsonl
# Each line: {"which": "main"|"this", "round": k, ...bench sim's JSON}. The rounds alternate so
# both see the same load on the machine; quote the medians of core_x_realtime.
main=$1; this=$2; rounds=${3:-3}
k=1
while [ "$k" -le "$rounds" ]; do
  for which in main this; do
    if [ "$which" = main ]; then bin=$main; else bin=$this; fi
    printf '{"which": "%s", "round": %d, "result": ' "$which" "$k"
    "$bin" bench sim --controller traction --runs 3 2>/dev/null | tr -d '\n'
    printf '}\n'
  done
  k=$((k + 1))
done
