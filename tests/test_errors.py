"""One error type per kind, each printed by the CLI as one line with exit status 2; a closed
socket is an error, not a timeout."""

from __future__ import annotations

import pytest

from auv_hil.cli import main
from auv_hil.errors import ConfigError, NumericalError, ServiceError
from auv_hil.harness.procs import free_port
from auv_hil.link.transport.udp import UdpTransport


def test_kinds_are_distinct():
    assert not issubclass(ServiceError, ConfigError) and not issubclass(ConfigError, ServiceError)
    assert issubclass(NumericalError, ArithmeticError)


def test_a_closed_socket_is_an_error_not_a_timeout():
    t = UdpTransport("127.0.0.1", free_port(), listen=True)
    assert t.recv(0.01) is None          # nothing there: a timeout
    t.close()
    with pytest.raises(ServiceError, match="closed"):
        t.recv(0.01)


@pytest.mark.parametrize("exc", [ConfigError("bad key 'x'"), ServiceError("plant died"),
                                 NumericalError("pitch singular")])
def test_cli_prints_one_line_and_exits_2(monkeypatch, capsys, exc):
    import auv_hil.offline.simulate as sim

    def boom(*a, **k):
        raise exc
    monkeypatch.setattr(sim, "simulate_open_loop", boom)
    code = main(["simulate", "--scenario", "no-current", "--out", "/dev/null"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and str(exc) in err and "Traceback" not in err


def test_an_unreachable_peer_is_not_an_error():
    """ICMP 'port unreachable' from a controller that is not up yet is not a failure."""
    t = UdpTransport("127.0.0.1", free_port(), listen=False)
    t.send(b"x")
    assert t.recv(0.05) is None
    t.close()
