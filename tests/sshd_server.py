"""A real OpenSSH server for the remote tests: Debian's ``sshd`` (``make test`` installs ``openssh-server``) on a
free port of 127.0.0.1, with a throw-away host key and a throw-away client key, accepting only that key.

The client side lives in its own ``HOME`` (``<root>/home``: the key as ``.ssh/id_ed25519`` and the host key in
``.ssh/known_hosts``), so nothing of the user's own SSH set-up is read or changed.
"""

from __future__ import annotations

import getpass
import os
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass
class SshServer:
    process: subprocess.Popen
    port: int
    user: str
    home: Path  # the client's HOME
    keyfile: Path  # the client's private key

    def url(self, path: Path) -> str:
        """An ``ssh://`` URL of ``path`` on this server, as DVC's remotes take it."""
        return f"ssh://{self.user}@127.0.0.1:{self.port}{path}"

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


def start_sshd(root: Path, timeout_s: float = 20) -> SshServer:
    """Start ``sshd -D`` with its config, keys and log under ``root``; returns once it accepts connections."""
    sshd = shutil.which("sshd") or "/usr/sbin/sshd"
    assert Path(sshd).is_file(), "sshd is needed (make test installs it: apt-get install openssh-server)"
    home = root / "home"
    (home / ".ssh").mkdir(parents=True)
    for key in (root / "host_key", home / ".ssh" / "id_ed25519"):
        subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-C", "kw-test", "-f", str(key)], check=True)
    authorized = root / "authorized_keys"
    authorized.write_text((home / ".ssh" / "id_ed25519.pub").read_text())
    authorized.chmod(0o600)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = root / "sshd_config"
    config.write_text(
        "\n".join(
            [
                f"Port {port}",
                "ListenAddress 127.0.0.1",
                f"HostKey {root / 'host_key'}",
                f"AuthorizedKeysFile {authorized}",
                "PasswordAuthentication no",
                "KbdInteractiveAuthentication no",
                "UsePAM no",
                "StrictModes no",
                "PermitRootLogin prohibit-password",
                f"PidFile {root / 'sshd.pid'}",
                "Subsystem sftp internal-sftp",
                "",
            ]
        )
    )
    if os.geteuid() == 0:
        Path("/run/sshd").mkdir(exist_ok=True)  # sshd's privilege separation directory
    log = open(root / "sshd.log", "w")
    process = subprocess.Popen([sshd, "-D", "-e", "-f", str(config)], stdout=log, stderr=log)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), 0.5).close()
            break
        except OSError:
            if process.poll() is not None or time.monotonic() > deadline:
                process.kill()
                raise AssertionError(f"sshd did not start: {(root / 'sshd.log').read_text()[-500:]}")
            time.sleep(0.1)
    kind, key = (root / "host_key.pub").read_text().split()[:2]
    (home / ".ssh" / "known_hosts").write_text(f"[127.0.0.1]:{port} {kind} {key}\n")
    return SshServer(process, port, getpass.getuser(), home, home / ".ssh" / "id_ed25519")
