#!/usr/bin/env bash
# Lockstep ticks per second and the world's CPU of one run laid out three ways, on this machine:
#
#   ipc      every role over shared memory;
#   zenoh    the world and observer over zenoh, every robot with a zenoh session of its own;
#   bridged  HOSTS network namespaces (test hosts joined by a Linux bridge, as tests/hosts.rs
#            makes them), robots split evenly over them, each host's robots over ipc behind
#            its `swarm bridge`; the world and the observer on host 0.
#
# Each arm runs the roles as the README's multi-machine commands start them, the world under
# /usr/bin/time. Prints one line per arm: ticks/s (steps over the observer's wall time), the
# world's CPU seconds, and for bridged runs each bridge's traffic (payload bytes a tick, both
# ways, from its own counters). Needs root for the namespaces (bridged only).
#
#   tools/hosts_bench.sh [--robots N] [--hosts H] [--steps S] [--arms ipc,zenoh,bridged]
#
# The scenario is swarm bench's: N robots on a circle of radius max(150, 1.5 N) m, none
# arriving within the steps. Build first: cargo build --release.
set -euo pipefail

robots=1000
hosts=4
steps=100
arms=ipc,zenoh,bridged
while [ $# -gt 0 ]; do
    case "$1" in
        --robots) robots=$2; shift 2 ;;
        --hosts) hosts=$2; shift 2 ;;
        --steps) steps=$2; shift 2 ;;
        --arms) arms=$2; shift 2 ;;
        *) echo "unknown flag $1" >&2; exit 2 ;;
    esac
done

here=$(cd "$(dirname "$0")/.." && pwd)
swarm=${SWARM:-$here/target/release/swarm}
[ -x "$swarm" ] || { echo "no $swarm: cargo build --release" >&2; exit 2; }
scratch=$(mktemp -d)
tag=ohb$$
children=()

cleanup() {
    for pid in "${children[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
    sleep 1
    for pid in "${children[@]}"; do kill -KILL "$pid" 2>/dev/null || true; done
    for ns in $(ip netns list 2>/dev/null | awk '{print $1}' | grep "^$tag-" || true); do
        ip netns pids "$ns" 2>/dev/null | xargs -r kill -KILL 2>/dev/null || true
        ip netns del "$ns" 2>/dev/null || true
    done
    "$swarm" clean >/dev/null 2>&1 || true
    rm -rf "$scratch"
}
trap cleanup EXIT INT TERM

radius=$(( robots * 3 / 2 > 150 ? robots * 3 / 2 : 150 ))
cat > "$scratch/scenario.toml" <<EOF
name = "hosts-bench-$robots"
description = "$robots robots on a circle of radius $radius m"
dt = 0.1
max_steps = $steps
seed = 5

[defaults]
radius = 2.0
max_speed = 10.0
max_accel = 20.0
neighbor_dist = 15.0
max_neighbors = 10
time_horizon = 2.0
time_horizon_obst = 2.0
goal_tolerance = 1.0
arrival_speed = 0.5

[[circle]]
count = $robots
radius = $radius
EOF

# The robots of host k of h: an even split of 0..robots.
range_of() {
    local k=$1 h=$2
    echo "$(( k * robots / h ))-$(( (k + 1) * robots / h - 1 ))"
}

# Runs in host $1's namespace, or here with host "-".
on() {
    local host=$1; shift
    if [ "$host" = "-" ]; then "$@"; else ip netns exec "$tag-h$host" "$@"; fi
}

make_hosts() {
    ip netns add "$tag-sw"
    ip -n "$tag-sw" link add br0 type bridge
    ip -n "$tag-sw" link set br0 up
    for k in $(seq 0 $(( hosts - 1 ))); do
        ip netns add "$tag-h$k"
        ip -n "$tag-h$k" link add eth0 type veth peer name p$k netns "$tag-sw"
        ip -n "$tag-sw" link set p$k master br0
        ip -n "$tag-sw" link set p$k up
        ip -n "$tag-h$k" addr add "10.79.0.$(( k + 1 ))/24" dev eth0
        ip -n "$tag-h$k" link set eth0 up
        ip -n "$tag-h$k" link set lo up
    done
}

# Waits until host $1 (or "-") listens on TCP port $2.
await_port() {
    for _ in $(seq 300); do
        if on "$1" ss -ltn | grep -q ":$2 "; then return 0; fi
        sleep 0.1
    done
    echo "nothing listens on port $2" >&2
    return 1
}

arm() {
    local name=$1
    local run=hb-$name-$$
    local dir=$scratch/$name
    mkdir -p "$dir"
    local world_host=- observer_at="" world_at="" link=(--run-id "$run")
    case "$name" in
        ipc) link+=(--transport ipc) ;;
        zenoh) link+=(--transport zenoh); observer_at=tcp/127.0.0.1:7448; world_at=tcp/127.0.0.1:7447 ;;
        bridged)
            make_hosts
            world_host=0
            link+=(--transport zenoh)
            observer_at=tcp/10.79.0.1:7448
            world_at=tcp/10.79.0.1:7447
            ;;
    esac
    local observer=(observer --robots "$robots" --report "$dir/report.json")
    local world=(world "$scratch/scenario.toml" --algorithm orca-fl)
    if [ -n "$observer_at" ]; then
        observer+=(--listen "$observer_at")
        world+=(--listen "$world_at" --connect "$observer_at")
    fi
    on "$world_host" "$swarm" "${observer[@]}" "${link[@]}" > /dev/null 2> "$dir/observer.log" &
    children+=($!)
    local observer_pid=$!
    if [ -n "$observer_at" ]; then await_port "$world_host" 7448; else sleep 1; fi
    on "$world_host" /usr/bin/time -o "$dir/world.time" -f "%e %U %S" \
        "$swarm" "${world[@]}" "${link[@]}" > /dev/null 2> "$dir/world.log" &
    children+=($!)
    local world_pid=$!
    [ -z "$world_at" ] || await_port "$world_host" 7447
    local agents_pids=()
    if [ "$name" = bridged ]; then
        for k in $(seq 0 $(( hosts - 1 ))); do
            on "$k" "$swarm" agents --ids "$(range_of "$k" "$hosts")" --robots "$robots" --bridge \
                "${link[@]}" --connect "$world_at" > "$dir/bridge-$k.json" 2> "$dir/agents-$k.log" &
            children+=($!)
            agents_pids+=($!)
        done
    else
        local connect=()
        [ -z "$world_at" ] || connect=(--connect "$world_at")
        "$swarm" agents --ids "0-$(( robots - 1 ))" --robots "$robots" "${link[@]}" "${connect[@]}" \
            > /dev/null 2> "$dir/agents.log" &
        children+=($!)
        agents_pids+=($!)
    fi
    wait "$world_pid" || { echo "$name: the world failed" >&2; tail -5 "$dir/world.log" >&2; return 1; }
    wait "$observer_pid" || { echo "$name: the observer failed" >&2; tail -5 "$dir/observer.log" >&2; return 1; }
    for pid in "${agents_pids[@]}"; do wait "$pid" || true; done
    python3 - "$name" "$dir" "$hosts" <<'EOF'
import glob, json, sys
name, directory, hosts = sys.argv[1], sys.argv[2], int(sys.argv[3])
report = json.load(open(f"{directory}/report.json"))
elapsed, user, system = (float(x) for x in open(f"{directory}/world.time").read().split()[-3:])
line = (f"{name}: {report['robots']} robots, {report['steps']} steps, "
        f"{report['steps'] / report['wall_time_s']:.1f} ticks/s, world CPU {user + system:.1f} s "
        f"(user {user:.1f}, system {system:.1f}) over {elapsed:.1f} s")
bridges = []
for path in sorted(glob.glob(f"{directory}/bridge-*.json")):
    for text in open(path).read().splitlines():
        try:
            traffic = json.loads(text)
        except ValueError:
            continue
        ticks = max(traffic["last_tick"], 1)
        way = lambda side: sum(flow["bytes"] for flow in traffic[side].values()) / ticks
        bridges.append(f"{traffic['robots'][0]}-{traffic['robots'][1]}: "
                       f"{way('to_robots'):.0f} B/tick in, {way('from_robots'):.0f} out")
if bridges:
    line += "; bridges " + ", ".join(bridges)
print(line, flush=True)
EOF
    if [ "$name" = bridged ]; then
        for ns in $(ip netns list | awk '{print $1}' | grep "^$tag-"); do ip netns del "$ns"; done
    fi
}

for name in ${arms//,/ }; do
    arm "$name"
done
