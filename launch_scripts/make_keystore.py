#!/usr/bin/env python3
"""Make a ROS 2 security keystore with plain openssl (sros2 is not on the package registries).

    launch_scripts/make_keystore.py KEYSTORE                  # the project's node enclaves
    launch_scripts/make_keystore.py KEYSTORE --enclave /talker --enclave /listener

The layout is the one `ros2 security create_keystore` / `create_enclave` make, so that rcl
(ROS_SECURITY_KEYSTORE + ROS_SECURITY_ENCLAVE_OVERRIDE) and an sros2 user find their way:

    KEYSTORE/public/ca.cert.pem             one self-signed CA (EC prime256v1, SHA-256),
    KEYSTORE/public/{identity,permissions}_ca.cert.pem -> ca.cert.pem   used as both CAs
    KEYSTORE/private/ca.key.pem, {identity,permissions}_ca.key.pem -> ca.key.pem
    KEYSTORE/enclaves/governance.xml, governance.p7s    (S/MIME, signed by the permissions CA)
    KEYSTORE/enclaves/<enclave>/cert.pem, key.pem       identity, subject CN=<enclave>
    KEYSTORE/enclaves/<enclave>/permissions.xml, permissions.p7s
    KEYSTORE/enclaves/<enclave>/{identity_ca.cert.pem, permissions_ca.cert.pem, governance.p7s}
                                                        relative links to the shared files

Policy. The governance refuses unauthenticated participants, encrypts discovery, liveliness
and data on every topic, and enforces read and write access control, on domains `--domains`
(0-232 by default: every id ROS allows, so the test domains 1-100 are covered). Each enclave's
permissions allow every topic, except that only the enclaves named by `--cmd-vel-writer`
(the injector and the policy: the interface's publishers of the executed command) may publish
`hsr/cmd_vel` (DDS topic `rt/hsr/cmd_vel`, also under a namespace: `rt/*/hsr/cmd_vel`); for
every other enclave that publish is a deny rule ahead of the allow rule (first match wins).

Re-running on an existing keystore keeps its CA and its enclaves and adds the missing ones.
Nothing here imports ROS: it runs with any Python 3.8+ and the openssl command.
"""

import argparse
import datetime
import os
import subprocess
import sys
import tempfile
from pathlib import Path

# The project's nodes (docs/interface.md, Executables) and the session's own probe/driver node.
DEFAULT_ENCLAVES = (
    "/sim",
    "/teleop",
    "/injector",
    "/recorder",
    "/trainer",
    "/policy",
    "/console",
    "/joy",
    "/foxglove",
    "/replay",
    "/session",
)
CMD_VEL_WRITERS = ("injector", "policy")  # last part of an enclave that may publish hsr/cmd_vel
CMD_VEL_TOPICS = ("rt/hsr/cmd_vel", "rt/*/hsr/cmd_vel")
CA_NAME = "dart_teleop keystore CA"
SHARED = ("identity_ca.cert.pem", "permissions_ca.cert.pem")

GOVERNANCE = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      {domains}
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"""

PERMISSIONS = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{enclave}">
      <subject_name>CN={enclave}</subject_name>
      <validity>
        <not_before>{not_before}</not_before>
        <not_after>{not_after}</not_after>
      </validity>
{rules}
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
"""

DENY_CMD_VEL = """      <deny_rule>
        {domains}
        <publish>
          <topics>{topics}</topics>
        </publish>
      </deny_rule>
"""

ALLOW_ALL = """      <allow_rule>
        {domains}
        <publish>
          <topics><topic>*</topic></topics>
        </publish>
        <subscribe>
          <topics><topic>*</topic></topics>
        </subscribe>
      </allow_rule>"""


def openssl(*args: str, config: str | None = None) -> None:
    """Run openssl; on failure raise with its own message."""
    env = {**os.environ, "OPENSSL_CONF": config} if config else None
    done = subprocess.run(["openssl", *args], capture_output=True, text=True, env=env)
    if done.returncode != 0:
        raise RuntimeError(f"openssl {' '.join(args[:2])} failed: {done.stderr.strip()}")


def domains_xml(spec: str) -> str:
    """`0-232` or `7` -> the <domains> element; a clear error for anything else."""
    low, _, high = spec.partition("-")
    try:
        low_id, high_id = int(low), int(high or low)
    except ValueError:
        raise ValueError(
            f"--domains: expected ID or MIN-MAX (ROS domain ids 0-232); got {spec!r}"
        ) from None
    if not 0 <= low_id <= high_id <= 232:
        raise ValueError(f"--domains: expected 0 <= MIN <= MAX <= 232; got {spec!r}")
    if low_id == high_id:
        return f"<domains><id>{low_id}</id></domains>"
    return f"<domains><id_range><min>{low_id}</min><max>{high_id}</max></id_range></domains>"


def check_enclave(name: str) -> str:
    """An enclave is an absolute path of ROS name tokens: `/sim`, `/robot2/injector`."""
    parts = name.split("/")
    ok = (
        name.startswith("/")
        and len(parts) > 1
        and all(
            p and (p[0].isalpha() or p[0] == "_") and all(c.isalnum() or c == "_" for c in p)
            for p in parts[1:]
        )
    )
    if not ok:
        raise ValueError(
            f"--enclave: expected an absolute path of ROS name tokens such as "
            f"/sim or /robot2/injector; got {name!r}"
        )
    return name


def sign(xml: Path, signed: Path, keystore: Path) -> None:
    """Cleartext (detached) S/MIME signature by the permissions CA, as DDS-Security reads it."""
    openssl(
        "smime",
        "-sign",
        "-text",
        "-md",
        "sha256",
        "-in",
        str(xml),
        "-out",
        str(signed),
        "-signer",
        str(keystore / "public/permissions_ca.cert.pem"),
        "-inkey",
        str(keystore / "private/permissions_ca.key.pem"),
    )


def link(target: Path, at: Path) -> None:
    """A relative symlink `at` -> `target` (the keystore can move as a whole)."""
    if at.is_symlink() or at.exists():
        at.unlink()
    at.symlink_to(os.path.relpath(target, at.parent))


def make_ca(keystore: Path, days: int) -> None:
    public, private = keystore / "public", keystore / "private"
    for folder in (public, private, keystore / "enclaves"):
        folder.mkdir(parents=True, exist_ok=True)
    if not (public / "ca.cert.pem").exists():
        key = private / "ca.key.pem"
        openssl(
            "genpkey",
            "-algorithm",
            "EC",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
            "-out",
            str(key),
        )
        key.chmod(0o600)
        openssl(
            "req",
            "-x509",
            "-new",
            "-key",
            str(key),
            "-sha256",
            "-days",
            str(days),
            "-subj",
            f"/CN={CA_NAME}",
            "-addext",
            "basicConstraints=critical,CA:TRUE,pathlen:1",
            "-out",
            str(public / "ca.cert.pem"),
        )
    for name in SHARED:
        link(public / "ca.cert.pem", public / name)
        link(private / "ca.key.pem", private / name.replace(".cert.", ".key."))


def make_governance(keystore: Path, domains: str) -> None:
    xml = keystore / "enclaves/governance.xml"
    xml.write_text(GOVERNANCE.format(domains=domains))
    sign(xml, keystore / "enclaves/governance.p7s", keystore)


def make_enclave(keystore: Path, enclave: str, domains: str, days: int, writers) -> bool:
    """Identity and permissions of one enclave; False when it exists already (kept)."""
    folder = keystore / "enclaves" / enclave.lstrip("/")
    if (folder / "key.pem").exists():
        link(keystore / "enclaves/governance.p7s", folder / "governance.p7s")
        return False
    folder.mkdir(parents=True, exist_ok=True)
    for name in SHARED:
        link(keystore / "public" / name, folder / name)
    link(keystore / "enclaves/governance.p7s", folder / "governance.p7s")
    key, cert = folder / "key.pem", folder / "cert.pem"
    openssl(
        "genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-out", str(key)
    )
    key.chmod(0o600)
    with tempfile.TemporaryDirectory() as tmp:
        # A config file, not -subj: the common name is a path and -subj splits on "/".
        conf = Path(tmp) / "req.cnf"
        conf.write_text(
            "[req]\nprompt = no\ndistinguished_name = dn\n[dn]\n"
            f"CN = {enclave}\n[ext]\nbasicConstraints = critical,CA:FALSE\n"
        )
        csr = Path(tmp) / "req.csr"
        openssl("req", "-new", "-key", str(key), "-config", str(conf), "-out", str(csr))
        openssl(
            "x509",
            "-req",
            "-in",
            str(csr),
            "-sha256",
            "-days",
            str(days),
            "-CA",
            str(keystore / "public/identity_ca.cert.pem"),
            "-CAkey",
            str(keystore / "private/identity_ca.key.pem"),
            "-set_serial",
            str(int.from_bytes(os.urandom(8), "big")),
            "-extfile",
            str(conf),
            "-extensions",
            "ext",
            "-out",
            str(cert),
        )
    now = datetime.datetime.now(datetime.UTC).replace(microsecond=0, tzinfo=None)
    rules = ALLOW_ALL.format(domains=domains)
    if enclave.rsplit("/", 1)[-1] not in writers:
        topics = "".join(f"<topic>{t}</topic>" for t in CMD_VEL_TOPICS)
        rules = DENY_CMD_VEL.format(domains=domains, topics=topics) + rules
    xml = folder / "permissions.xml"
    xml.write_text(
        PERMISSIONS.format(
            enclave=enclave,
            rules=rules,
            not_before=(now - datetime.timedelta(days=1)).isoformat(),
            not_after=(now + datetime.timedelta(days=days)).isoformat(),
        )
    )
    sign(xml, folder / "permissions.p7s", keystore)
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("keystore", type=Path, help="keystore directory (made or extended)")
    parser.add_argument(
        "--enclave",
        action="append",
        default=None,
        metavar="PATH",
        help=f"an enclave to add (repeatable); default: {' '.join(DEFAULT_ENCLAVES)}",
    )
    parser.add_argument("--domains", default="0-232", help="ROS domain ids: ID or MIN-MAX (0-232)")
    parser.add_argument("--days", type=int, default=3650, help="validity of certificates (3650)")
    parser.add_argument(
        "--cmd-vel-writer",
        action="append",
        default=None,
        metavar="NAME",
        help=f"enclave name allowed to publish hsr/cmd_vel (repeatable); "
        f"default: {' '.join(CMD_VEL_WRITERS)}",
    )
    args = parser.parse_args(argv)
    try:
        domains = domains_xml(args.domains)
        enclaves = [check_enclave(e) for e in (args.enclave or DEFAULT_ENCLAVES)]
        if args.days < 1:
            raise ValueError(f"--days: expected a number of days >= 1; got {args.days}")
        writers = tuple(args.cmd_vel_writer or CMD_VEL_WRITERS)
        keystore = args.keystore.resolve()
        make_ca(keystore, args.days)
        make_governance(keystore, domains)
        for enclave in enclaves:
            made = make_enclave(keystore, enclave, domains, args.days, writers)
            print(f"{'made' if made else 'kept'} enclave {enclave}")
    except (ValueError, RuntimeError, FileNotFoundError) as error:
        print(f"make_keystore: {error}", file=sys.stderr)
        return 2
    print(f"keystore {keystore}: export ROS_SECURITY_KEYSTORE={keystore}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
