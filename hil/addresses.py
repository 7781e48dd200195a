"""Connection strings and ports, checked where they enter: a clear one-line error naming the
argument, before anything connects, binds or waits (pymavlink would raise an OverflowError
after its connect timeout for port 99999, and "invalid literal for int()" for ``foo:bar``).
Imports nothing heavy."""

from __future__ import annotations

import ipaddress
import os
import socket

NETWORK_SCHEMES = ("udpin", "udpout", "udp", "tcp", "tcpin")
CONNECT_FORMS = ("udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial DEVICE[,BAUD] such "
                 "as /dev/ttyTHS0,921600")


def check_port(value, what: str, *, allow_zero: bool = False) -> int:
    """``value`` as a TCP/UDP port, 1-65535 (0, pick a free one, where ``allow_zero``)."""
    low = 0 if allow_zero else 1
    try:
        port = int(str(value))
    except ValueError:
        port = -1
    if not low <= port <= 65535:
        raise ValueError(f"{what} must be in [{low}, 65535], got {value!r}")
    return port


def _host(host: str, what: str, text: str) -> str:
    if not host:
        raise ValueError(f"{what} needs a host before the port, got {text!r}")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        try:
            socket.getaddrinfo(host, None)
        except (socket.gaierror, UnicodeError):
            raise ValueError(f"{what}: host {host!r} does not resolve, in {text!r}") from None
    return host


def check_connect(text, what: str = "--connect") -> str:
    """A pymavlink connection string the bridge can open: a network endpoint, or a serial
    device that exists with an optional positive baud rate. Returns ``text`` unchanged."""
    text = str(text).strip()
    scheme, sep, rest = text.partition(":")
    if sep and scheme in NETWORK_SCHEMES:
        host, sep, port = rest.rpartition(":")
        if not sep:
            raise ValueError(f"{what} must be {CONNECT_FORMS}, got {text!r}")
        _host(host, what, text)
        check_port(port, f"the port of {what}")
        return text
    if text.startswith("/") or text.upper().startswith("COM"):
        device, sep, baud = text.partition(",")
        if sep and not (baud.isdigit() and int(baud) > 0):
            raise ValueError(f"{what}: the baud rate after the comma must be a positive integer, "
                             f"got {baud!r}")
        if not os.path.exists(device):
            raise ValueError(f"{what}: serial device {device!r} does not exist")
        return text
    raise ValueError(f"{what} must be {CONNECT_FORMS}, got {text!r}")


def check_listen(text, what: str = "--listen") -> tuple[str, int]:
    """``udpin:HOST:PORT`` for the simulated vehicle, port 0 for a free one: (host, port)."""
    text = str(text).strip()
    scheme, _, rest = text.partition(":")
    host, sep, port = rest.rpartition(":")
    if scheme != "udpin" or not sep:
        raise ValueError(f"{what} must be udpin:HOST:PORT (port 0 picks a free one), got {text!r}")
    return _host(host, what, text), check_port(port, f"the port of {what}", allow_zero=True)


def bind_error(exc: OSError, what: str, host: str, port: int) -> ValueError:
    """The one-line error for a socket that could not be bound: a port in use, or an address
    that is not this machine's."""
    reason = exc.strerror or str(exc)
    return ValueError(f"{what}: cannot serve on {host}:{port}: {reason}")


def is_loopback(text: str) -> bool:
    """Whether the link of connection string ``text`` stays on this machine: a network endpoint
    on a loopback address. A serial device is a radio or a cable to another machine: not."""
    scheme, _, rest = str(text).strip().partition(":")
    if scheme not in NETWORK_SCHEMES:
        return False
    host = rest.rpartition(":")[0]
    try:
        infos = socket.getaddrinfo(host, None)
    except (socket.gaierror, UnicodeError):
        return False
    return all(ipaddress.ip_address(info[4][0]).is_loopback for info in infos)


def check_signing(text: str, what: str, key, unsigned: bool, warn) -> None:
    """Signing is the default off this machine: without a key, a link that leaves it is refused
    unless ``unsigned`` opts out, and then ``warn`` says what that means."""
    if key is not None or is_loopback(text):
        return
    if not unsigned:
        raise ValueError(f"{what} {text!r} leaves this machine: give --key (stepnav hil keygen makes "
                         f"one) so that only a holder of the key can drive the robot, or pass "
                         f"--unsigned to run without signing")
    warn(f"{what} {text!r} leaves this machine unsigned (--unsigned): anyone who can reach it "
         f"can command the robot as system {255 if what == '--connect' else 'SYSID_MYGCS'}")
