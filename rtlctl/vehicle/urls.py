"""Checks a --connect URL before MAVSDK sees it, so a typo gets a fix instead of a bare error code.

Pure (no MAVSDK import): the accepted forms are the ones MAVSDK 4.1 parses, minus the deprecated
`udp://`/`tcp://` spellings, plus a concrete suggestion for the common mistakes.
"""

from __future__ import annotations

import re

from rtlctl.base.errors import NoVehicleError, UsageError
from rtlctl.base.inputs import ascii_int

DEFAULT_CONNECT = "udpin://127.0.0.1:14540"  # PX4 SITL's API link, loopback only

ACCEPTED_FORMS = (
    "udpin://HOST:PORT, udpout://HOST:PORT, tcpin://HOST:PORT, tcpout://HOST:PORT, "
    "serial:///dev/PATH[:BAUD]"
)

_NET_RE = re.compile(r"^(udpin|udpout|tcpin|tcpout)://(?P<host>[^:/]*)(?::(?P<port>[^:/]*))?$")
_IPV6_RE = re.compile(r"^(udpin|udpout|tcpin|tcpout)://\[[^\]]*\](?::(?P<port>[^:/]*))?$")
_IPV4_RE = re.compile(r"^[0-9]{1,3}(\.[0-9]{1,3}){3}$", re.ASCII)
_SERIAL_RE = re.compile(
    r"^(serial|serial_flowcontrol)://(?P<path>/[^:\s]+|COM[0-9]+)(?::(?P<baud>[^:]*))?$"
)


def _bad(url: str, problem: str, fix: str | None = None) -> UsageError:
    hint = f" Try {fix}." if fix else ""
    return UsageError(
        f"bad --connect URL {url!r}: {problem}.{hint} Accepted forms: {ACCEPTED_FORMS}."
    )


def _port_ok(port: str | None) -> bool:
    number = ascii_int(port) if port is not None else None
    return number is not None and 1 <= number <= 65535


def _ipv4_ok(host: str) -> bool:
    return bool(_IPV4_RE.match(host)) and all(int(p) <= 255 for p in host.split("."))


def validate_connection_url(url: str) -> str:
    """Return the URL unchanged if MAVSDK 4.1 accepts it; raise UsageError (exit 2) otherwise."""
    url = url.strip()
    if not url:
        raise _bad(url, "it is empty", "udpin://127.0.0.1:14540")
    if ascii_int(url) is not None:
        raise _bad(url, "a bare port is not a URL", f"udpin://127.0.0.1:{url}")
    if re.search(r"\s", url):  # MAVSDK refuses these only at connect time, with a bare code
        raise _bad(url, "it contains whitespace, which no MAVSDK URL has; remove it")
    ipv6 = _IPV6_RE.match(url)
    if ipv6:
        scheme = url.split("://", 1)[0]
        port = ipv6.group("port") if _port_ok(ipv6.group("port")) else "14540"
        raise _bad(url, "MAVSDK 4.1 takes IPv4 addresses only", f"{scheme}://127.0.0.1:{port}")
    legacy = re.match(r"^(udp|tcp)://([^:/]*):(\d+)$", url)
    if legacy:
        scheme, host, port = legacy.groups()
        if scheme == "udp":
            fix = f"udpin://{host or '0.0.0.0'}:{port}"
        else:
            fix = f"tcpout://{host or '127.0.0.1'}:{port}"
        raise _bad(url, f"'{scheme}://' is deprecated in MAVSDK 4", fix)
    net = _NET_RE.match(url)
    if net:
        scheme = url.split("://", 1)[0]
        host, port = net.group("host"), net.group("port")
        if not host:
            listen = scheme in ("udpin", "tcpin")
            fix = f"{scheme}://127.0.0.1:{port or 14540}"
            if listen:
                fix += (
                    f" (this machine only) or {scheme}://0.0.0.0:{port or 14540} (every interface)"
                )
            raise _bad(url, "MAVSDK 4.1 needs a host before the port", fix)
        if not _port_ok(port):
            raise _bad(url, "the port must be a number 1-65535", f"{scheme}://{host}:14540")
        if (scheme in ("udpin", "tcpin") or host.lower() == "localhost") and not _ipv4_ok(host):
            what = "of this machine " if scheme in ("udpin", "tcpin") else ""
            raise _bad(
                url,
                f"MAVSDK 4.1 needs a numeric IPv4 address {what}(a.b.c.d), not {host!r}",
                f"{scheme}://127.0.0.1:{port}",
            )
        return url
    serial = _SERIAL_RE.match(url)
    if serial:
        baud = serial.group("baud")
        baud_n = ascii_int(baud) if baud is not None else None
        if baud is not None and not (baud_n is not None and 0 < baud_n <= 10_000_000):
            fix = f"serial://{serial.group('path')}:57600"
            raise _bad(url, "the baud rate must be a number", fix)
        return url
    if url.startswith("serial://") and not url.startswith("serial:///"):
        raise _bad(url, "a serial device path starts with '/'", "serial:///dev/ttyUSB0:57600")
    if re.match(r"^serial(_flowcontrol)?:", url):
        device = url.split(":", 1)[1].lstrip("/").split(":")[0] or "dev/ttyUSB0"
        fix = f"serial://{device}:57600" if re.match(r"^COM[0-9]+$", device) else (
            f"serial:///{device}:57600"
        )
        raise _bad(url, "a serial URL is serial:// followed by the device path", fix)
    if "://" not in url:
        raise _bad(url, "it has no scheme", f"udpin://{url}" if ":" in url else None)
    scheme = url.split("://", 1)[0]
    raise _bad(url, f"unknown scheme '{scheme}'")


def cannot_open(url: str, reason: str) -> UsageError | NoVehicleError:
    """MAVSDK could not open the link: a malformed URL is exit 2; a port another program holds,
    an address not on this machine or a missing device means no vehicle can be heard (exit 3)."""
    if reason == "CONNECTION_URL_INVALID":
        return UsageError(
            f"MAVSDK rejected --connect URL {url!r} (CONNECTION_URL_INVALID). Accepted "
            "forms: udpin://HOST:PORT, udpout://HOST:PORT, tcpin://HOST:PORT, "
            "tcpout://HOST:PORT, serial:///dev/PATH[:BAUD]"
        )
    if reason == "BIND_ERROR":
        hint = (
            "another program (QGroundControl, MAVProxy, another rtlctl) already listens on that "
            "port, or the address is not one of this machine's: close it, or pass another "
            "--connect URL (udpin://127.0.0.1:PORT or udpin://0.0.0.0:PORT)"
        )
    elif url.startswith("serial://"):
        hint = (
            "check that the device exists (ls /dev/tty*), the cable is plugged in and you may "
            "open it (group dialout), or pass another --connect URL"
        )
    else:
        hint = (
            "check that the port or device exists and no other program holds it, or pass "
            "another --connect URL"
        )
    return NoVehicleError(f"cannot open {url} ({reason}): {hint}")
