"""``auv-hil zenoh-router`` end to end, and the long-running commands' refusals of bad
arguments. The other commands run where their harness is tested, on the runs those tests make
anyway: ``demo`` and ``sitl`` in test_sitl.py, ``fuzz`` in test_fuzz.py, ``flood`` in
test_flood.py, ``bench`` in test_bench.py, ``soak`` in test_soak.py."""

from __future__ import annotations

import signal
import socket

import pytest

from auv_hil.cli import main
from auv_hil.harness.procs import free_port


@pytest.mark.slow
def test_zenoh_router_routes_between_clients_and_stops_on_sigterm(services):
    from auv_hil.link.transport.zenoh_link import ZenohTransport
    port = free_port(socket.SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{port}"
    router = services.spawn("router", "zenoh-router", "--listen", endpoint)

    def listening() -> bool:
        with socket.socket() as s:
            return s.connect_ex(("127.0.0.1", port)) == 0

    services.wait_until(listening, "the router to listen", timeout=60)
    vehicle = ZenohTransport("127.0.0.1", port, "vehicle", 3, zenoh_connect=endpoint)
    controller = ZenohTransport("127.0.0.1", port, "controller", 3, zenoh_connect=endpoint)
    try:   # clients reach each other only through the router
        got = []

        def delivered() -> bool:
            vehicle.send(b"state")
            got.append(controller.recv(0.1))
            return b"state" in got

        services.wait_until(delivered, "a state through the router", timeout=20)
    finally:
        vehicle.close()
        controller.close()
    router.signal(signal.SIGTERM)
    assert router.wait(timeout=10) == 0, router.describe()


def test_zenoh_router_refuses_a_public_endpoint(capsys):
    assert main(["zenoh-router", "--listen", "tcp/0.0.0.0:7447"]) == 2
    assert "--insecure" in capsys.readouterr().err


def test_the_commands_refuse_bad_arguments():
    for argv in (["fuzz", "--cases", "many"], ["flood", "--rate", "-5"],
                 ["demo", "--controllers", "mpc9"], ["soak", "--duration", "0"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2, argv
