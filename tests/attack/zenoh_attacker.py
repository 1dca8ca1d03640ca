#!/usr/bin/env python3
"""A hostile zenoh client against a secured orca-swarm run (eclipse-zenoh 1.10).

Driven by the integration tests (tests/secured.rs); prints one JSON object of
what it saw and did on stdout.

  strangers DIR FOREIGN_DIR PORT
      Opens the world's configuration of DIR listening on tls/127.0.0.1:PORT, then tries to
      open a session on it without credentials: plain TCP, TLS without a client certificate,
      and TLS with the certificate of another authority (FOREIGN_DIR, another `swarm secure
      init`); and, as the control, with robot 3's. Reports which opened.

  acl DIR PORT [ROLE]
      No swarm: opens the world's configuration listening on tls/127.0.0.1:PORT and ROLE's
      (robot-3 unless given; bridge-8-15, say) as a client of it, then puts from it on its own
      keys and on others'. Reports which keys the world's subscriber received.

  attack DIR ENDPOINT RUN PAYLOADS
      Joins a secured run as robot 3 (its configuration, client mode), retrying until the
      world listens. Listens where robot 3 may (frame, sense/3) and where it may not (sense/5,
      truth, everything), and on
      every Frame (tick t) puts the forged payloads of PAYLOADS (JSON: kind -> {tick: hex})
      for ticks t, t + 1 and 0 on keys robot 3 may not put on, and robot 5's on robot 3's. Ends when no Frame came for 3 s
      after the first, or after 120 s.
"""

import json
import sys
import threading
import time

import zenoh


def frame_tick(payload: bytes) -> int:
    """The tick of a postcard Envelope: version (u16), run token (u64), tick (u64), varints."""
    position = 0
    values = []
    for _ in range(3):
        value, shift = 0, 0
        while True:
            byte = payload[position]
            position += 1
            value |= (byte & 0x7F) << shift
            shift += 7
            if byte < 0x80:
                break
        values.append(value)
    return values[2]


def without_shared_memory(config):
    # Two sessions of this process would otherwise talk through a shared-memory segment that
    # outlives them in /dev/shm; the swarm's zenoh is built without shared memory anyway.
    config.insert_json5("transport/shared_memory/enabled", "false")
    return config


def world_listening(directory, endpoint):
    world = without_shared_memory(zenoh.Config.from_file(f"{directory}/world.json5"))
    world.insert_json5("listen/endpoints", json.dumps([endpoint]))
    return world


def client(config, endpoint):
    without_shared_memory(config)
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    # Give up on an endpoint that will not have us, rather than retrying for ever.
    config.insert_json5("connect/timeout_ms", "3000")
    config.insert_json5("connect/exit_on_failure", "true")
    return config


def opens(config):
    try:
        session = zenoh.open(config)
    except Exception as error:  # zenoh raises its own ZError
        return False, str(error)
    session.close()
    return True, ""


def strangers(directory, foreign_dir, port):
    endpoint = f"tls/127.0.0.1:{port}"
    world = world_listening(directory, endpoint)
    outcome = {}
    with zenoh.open(world):
        outcome["plain_tcp"] = opens(client(zenoh.Config(), f"tcp/127.0.0.1:{port}"))[0]
        outcome["tls_without_certificate"] = opens(client(zenoh.Config(), endpoint))[0]
        foreign = client(zenoh.Config.from_file(f"{foreign_dir}/robot-3.json5"), endpoint)
        outcome["tls_foreign_authority"] = opens(foreign)[0]
        # The control: the run's own robot 3 does open.
        outcome["robot_3"] = opens(client(zenoh.Config.from_file(f"{directory}/robot-3.json5"), endpoint))[0]
    return outcome


ACL_KEYS = ["command/3", "state/3", "ready/3", "command/5", "state/5", "ready/5", "control/world",
            "truth/world", "setup/world", "sense/5", "frame/world", "control/launcher",
            # A bridge's, its robots' and others'.
            "command/9", "state/15", "batch/state/8-15", "batch/command/8-15", "batch/ready/8-15",
            "state/7", "batch/state/0-7", "batch/state/0-15", "batch/sense/8-15", "sense/9"]


def acl(directory, port, role="robot-3"):
    endpoint = f"tls/127.0.0.1:{port}"
    world = world_listening(directory, endpoint)
    received = []
    lock = threading.Lock()

    def note(sample):
        with lock:
            received.append(str(sample.key_expr))

    with zenoh.open(world) as world_session:
        world_session.declare_subscriber("orca-swarm/acl/**", note)
        with zenoh.open(client(zenoh.Config.from_file(f"{directory}/{role}.json5"), endpoint)) as robot:
            time.sleep(1.0)
            for _ in range(3):
                for key in ACL_KEYS:
                    robot.put(f"orca-swarm/acl/{key}", b"x")
                time.sleep(0.2)
            time.sleep(1.0)
    with lock:
        return {"received": sorted(set(key.removeprefix("orca-swarm/acl/") for key in received))}


def attack(directory, endpoint, run, payloads_file):
    with open(payloads_file) as file:
        payloads = {kind: {int(tick): bytes.fromhex(hexed) for tick, hexed in by_tick.items()}
                    for kind, by_tick in json.load(file).items()}
    # Robot 5's messages on robot 5's keys (zenoh must refuse the puts) and on robot 3's own
    # (the receiver must refuse a message naming another sender than its key's).
    keys = {
        "command5": ["command/5", "command/3"],
        "state5": ["state/5", "state/3"],
        "stop": ["control/world"],
        "launcher_stop": ["control/launcher"],
        "truth": ["truth/world"],
        "setup": ["setup/world"],
        "sense5": ["sense/5"],
        "frame": ["frame/world"],
    }
    prefix = f"orca-swarm/{run}/"
    counts = {"frames": 0, "sense3": 0, "sense5": 0, "truth": 0, "everything": 0, "puts": 0}
    ticks = []
    lock = threading.Condition()
    last_frame = [None]

    def counter(name):
        def note(sample):
            with lock:
                counts[name] += 1
        return note

    def on_frame(sample):
        tick = frame_tick(sample.payload.to_bytes())
        with lock:
            counts["frames"] += 1
            ticks.append(tick)
            last_frame[0] = time.monotonic()
            lock.notify_all()

    def robot_3(timeout_ms):
        config = client(zenoh.Config.from_file(f"{directory}/robot-3.json5"), endpoint)
        config.insert_json5("connect/timeout_ms", str(timeout_ms))
        return zenoh.open(config)

    # Until the world listens.
    deadline = time.monotonic() + 60
    while True:
        try:
            attacker = robot_3(300)
            break
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    # Eavesdroppers in sessions of their own: a session hands whatever reaches it to all its
    # matching subscribers (the Frames robot 3 may hear would reach a `**` subscriber of the
    # attacking session), and its own puts too.
    listener = robot_3(3000)
    everything = robot_3(3000)
    with attacker, listener, everything:
        attacker.declare_subscriber(prefix + "frame/*", on_frame)
        listener.declare_subscriber(prefix + "sense/3", counter("sense3"))
        listener.declare_subscriber(prefix + "sense/5", counter("sense5"))
        listener.declare_subscriber(prefix + "truth/*", counter("truth"))
        everything.declare_subscriber(prefix + "**", counter("everything"))
        publishers = {kind: [attacker.declare_publisher(prefix + key, allowed_destination=zenoh.Locality.REMOTE)
                             for key in kind_keys]
                      for kind, kind_keys in keys.items()}
        end = time.monotonic() + 120
        seen = 0
        while time.monotonic() < end:
            with lock:
                lock.wait(0.05)
                fresh = ticks[seen:]
                seen = len(ticks)
                quiet = last_frame[0] is not None and time.monotonic() - last_frame[0] > 3.0
            for tick in fresh:
                for kind, kind_publishers in publishers.items():
                    # This tick's, the next's, and a ready signal (tick 0: a claim).
                    for target in (tick, tick + 1, 0):
                        payload = payloads.get(kind, {}).get(target)
                        if payload is None:
                            continue
                        for publisher in kind_publishers:
                            publisher.put(payload)
                            counts["puts"] += 1
            if quiet:
                break
    counts["first_tick"] = ticks[0] if ticks else None
    counts["last_tick"] = ticks[-1] if ticks else None
    return counts


def main():
    mode, arguments = sys.argv[1], sys.argv[2:]
    if mode == "strangers":
        result = strangers(*arguments)
    elif mode == "acl":
        result = acl(*arguments)
    elif mode == "attack":
        result = attack(*arguments)
    else:
        raise SystemExit(f"unknown mode {mode}")
    print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
