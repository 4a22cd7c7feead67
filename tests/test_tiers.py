"""The test tiers (tests/conftest.py): a test is an integration test by what it uses, and a test
outside that tier that opens an internet socket or starts a process fails, without starting it.

A small suite under this very conftest.py runs in its own pytest, as `make test-fast` runs ours
(``-m "not integration"``), then as the integration tier."""
from __future__ import annotations

import re
import sys
import textwrap
from pathlib import Path

CONFTEST = Path(__file__).with_name("conftest.py")

SUITE = textwrap.dedent('''
    import multiprocessing, os, socket, subprocess, sys, threading
    import pytest
    from conftest import integration_fixture

    def touch(name):                        # what a started process would leave behind
        return [sys.executable, "-c", f"open({name!r}, 'w').close()"]

    def test_udp_socket():
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM).close()

    def test_ipv6_socket():
        socket.socket(socket.AF_INET6, socket.SOCK_STREAM).close()

    def test_tcp_connection():
        socket.create_connection(("127.0.0.1", 9), timeout=0.1)

    def test_subprocess():
        subprocess.run(touch("ran-subprocess"))

    def test_subprocess_refused_even_if_caught():
        try:
            subprocess.run(touch("ran-caught"))
        except Exception:
            pass

    def test_os_system():
        os.system("touch ran-system")

    def test_fork():
        multiprocessing.get_context("fork").Process(target=lambda: open("ran-fork", "w").close()).start()

    def test_socket_in_a_thread():
        t = threading.Thread(target=lambda: socket.socket().close())
        t.start()
        t.join()

    def test_pure_code_and_local_sockets():
        a, b = socket.socketpair()
        a.close(), b.close()
        assert sum(range(4)) == 6

    @pytest.mark.integration
    def test_marked():
        socket.socket().close()
        subprocess.run(touch("ran-marked"), check=True)

    def test_with_a_conftest_fixture(free_port):
        socket.socket().close()

    @integration_fixture
    def helper_process():
        yield subprocess.run(touch("ran-fixture"), check=True)

    @pytest.fixture
    def built_on_it(helper_process):        # through another fixture counts too
        return helper_process

    def test_with_its_own_fixture(built_on_it):
        assert built_on_it.returncode == 0
''')


def outcomes(stdout: str) -> dict[str, set[str]]:
    """{"PASSED": {test names}, "FAILED": ..., "ERROR": ...} from pytest -rA's summary."""
    out: dict[str, set[str]] = {}
    for kind, name in re.findall(r"^(PASSED|FAILED|ERROR) \S+::(\w+)", stdout, re.M):
        out.setdefault(kind, set()).add(name)
    return out


def test_the_fast_tier_refuses_sockets_and_processes_and_the_integration_tier_has_them(processes, tmp_path):
    (tmp_path / "conftest.py").write_text(CONFTEST.read_text())
    (tmp_path / "test_suite.py").write_text(SUITE)
    pytest_cmd = (sys.executable, "-m", "pytest", "-q", "-rA", "-p", "no:cacheprovider", "-o",
                  "markers=integration: starts processes or opens sockets", "test_suite.py")
    fast = processes.run(*pytest_cmd, "-m", "not integration", cwd=tmp_path)
    got = outcomes(fast.stdout)
    assert got == {"FAILED": {"test_udp_socket", "test_ipv6_socket", "test_tcp_connection", "test_subprocess",
                              "test_subprocess_refused_even_if_caught", "test_os_system", "test_fork",
                              "test_socket_in_a_thread"},
                   "PASSED": {"test_pure_code_and_local_sockets"}}, fast.stdout
    assert "3 deselected" in fast.stdout, fast.stdout
    assert "it belongs in the integration tier" in fast.stdout
    assert not list(tmp_path.glob("ran-*")), list(tmp_path.glob("ran-*"))    # nothing was started
    slow = processes.run(*pytest_cmd, "-m", "integration", cwd=tmp_path)
    assert outcomes(slow.stdout) == {"PASSED": {"test_marked", "test_with_a_conftest_fixture",
                                                "test_with_its_own_fixture"}}, slow.stdout
    assert {p.name for p in tmp_path.glob("ran-*")} == {"ran-marked", "ran-fixture"}
