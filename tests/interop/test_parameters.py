"""The node's ROS parameters through the rcl_interfaces services, called as `ros2 param list/get/set
/mount_sim` calls them over Fast DDS (rmw_fastrtps_cpp's request/reply mapping: the reply names
the request by its related sample identity): the fast DDS probe's `param` mode."""

import signal
import time

from live_node import finish, probe, require_private_network, result, start_node

require_private_network()

DOMAIN = 71


def param(*words: str) -> dict:
    return result(probe("fastdds", DOMAIN, "param", *words))


def test_ros2_param_lists_gets_and_sets_with_range_checks_and_the_tick_follows(tmp_path):
    bag = tmp_path / "params"
    # Until stopped: each call below is a new Fast DDS participant that must discover the node,
    # which on a busy machine took longer than the 9 s run this test used to give them.
    node = start_node(DOMAIN, "b0", "--record", str(bag))
    try:
        names = set(param("list")["names"])
        for expected in ("model", "rate_hz", "engine", "substeps", "namespace", "excitation_topics",
                         "stale_timeout_s", "input_limit", "record", "excitation.enabled",
                         "excitation.scale", "load_cells.noise"):
            assert expected in names, names
        values = param("get", "model", "rate_hz", "engine", "record", "excitation.scale")["values"]
        assert values == {"model": "b0", "rate_hz": 4000, "engine": "rapier", "record": str(bag),
                          "excitation.scale": 1}, values

        # Read-only settings and bad values are refused with a reason and change nothing.
        refused = param("set", "rate_hz", "double", "8000")
        assert not refused["successful"] and "read-only" in refused["reason"], refused
        for bad in ("500", "-1", "nan"):
            refused = param("set", "excitation.scale", "double", bad)
            assert not refused["successful"] and "from 0 to 100" in refused["reason"], refused
        refused = param("set", "excitation.scale", "int", "2")
        assert not refused["successful"], refused
        refused = param("set", "excitation.enabled", "string", "yes")
        assert not refused["successful"], refused
        assert param("get", "rate_hz", "excitation.scale")["values"] == {"rate_hz": 4000, "excitation.scale": 1}

        # Writable ones reach the tick: half the built-in excitation, then none.
        time.sleep(0.5)
        assert param("set", "excitation.scale", "double", "0.5")["successful"]
        assert param("get", "excitation.scale")["values"] == {"excitation.scale": 0.5}
        time.sleep(1.0)
        assert param("set", "excitation.enabled", "bool", "false")["successful"]
        time.sleep(1.0)
    finally:
        node.send_signal(signal.SIGINT)
        finish(node)

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    applied = []
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/excitation/applied"]):
            applied.append(m.wrench.torque.x)
    # b0's built-in excitation is a 10 N·m chirp: per 0.1 s window its peak is 10, then 5, then 0.
    peaks = [max(abs(v) for v in applied[i:i + 400]) for i in range(4000, len(applied) - 400, 400)]
    levels = [10.0 if p > 9.8 else 5.0 if 4.9 < p <= 5.0 + 1e-12 else 0.0 if p == 0.0 else None for p in peaks]
    # A window that spans a change peaks in between: at most one per change.
    assert levels.count(None) <= 2, peaks
    seen = [v for v in levels if v is not None]
    assert seen == sorted(seen, reverse=True), f"the excitation went back up: {peaks}"
    assert {10.0, 5.0, 0.0} <= set(seen), peaks
