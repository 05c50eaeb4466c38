"""SROS2-style secured DDS for the graph's processes: enclave per node, env vars per child.

rcl reads four environment variables when a context starts: ROS_SECURITY_ENABLE=true turns
security on, ROS_SECURITY_KEYSTORE names the keystore (launch_scripts/make_keystore.py makes
one in sros2's layout), ROS_SECURITY_ENCLAVE_OVERRIDE picks the enclave (the folder under
KEYSTORE/enclaves/ holding this process's identity and permissions), and
ROS_SECURITY_STRATEGY=Enforce makes a missing enclave an error instead of a silent fall-back
to an unsecured participant (Permissive). `security_env` checks a keystore and returns those
variables for one child; `enclave_for` names a node's enclave (`/sim`, `/robot2/sim`);
`secure_graph_env` does both for every node of a graph.

The finding (docs/security.md): the Fast DDS in the PyPI wheels is built without its
security plugins (no `builtin.PKI-DH`, no `builtin.Access-Permissions`), so a node whose
enclave is found cannot be created at all, under either strategy:

    error creating node: This Fast DDS version doesn't have the security libraries
    Please compile Fast DDS using the -DSECURITY=ON CMake option

`fastdds_has_security` looks for the plugins in the library the rmw loads, without starting
a node, and `require_security` turns their absence into that explanation before a session
starts anything, so that `--secure KEYSTORE` fails at once with a clear error here and works
unchanged on a ROS 2 whose Fast DDS was built with -DSECURITY=ON.
"""

import os
import sys
from pathlib import Path

STRATEGIES = ("Enforce", "Permissive")
# What rmw_dds_common's get_security_files needs in an enclave (the three shared ones are links).
ENCLAVE_FILES = (
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
)
SECURITY_VARS = (
    "ROS_SECURITY_ENABLE",
    "ROS_SECURITY_STRATEGY",
    "ROS_SECURITY_KEYSTORE",
    "ROS_SECURITY_ENCLAVE_OVERRIDE",
)
# Strings the DDS-Security builtin plugins put in a Fast DDS library built with -DSECURITY=ON.
PLUGIN_MARKERS = (b"builtin.PKI-DH", b"builtin.Access-Permissions", b"builtin.AES-GCM-GMAC")
FASTDDS_LIBS = ("libfastrtps.so", "libfastdds.so")  # Fast DDS 2.x (Jazzy), 3.x (Kilted on)
NO_SECURITY = (
    "This Fast DDS version doesn't have the security libraries"
    "\nPlease compile Fast DDS using the -DSECURITY=ON CMake option"
)


class SecurityError(ValueError):
    """A keystore, enclave or strategy that cannot work; the message names the field."""


class SecurityUnavailable(RuntimeError):
    """The installed middleware cannot do DDS-Security at all (docs/security.md)."""


def enclave_for(executable: str, namespace: str = "/") -> str:
    """The enclave of a node: its executable under its namespace (`/sim`, `/robot2/sim`)."""
    if not executable or "/" in executable:
        raise SecurityError(
            f"enclave: expected an executable name such as 'sim'; got {executable!r}"
        )
    if not namespace.startswith("/"):
        raise SecurityError(
            f"namespace: expected an absolute namespace such as '/' or '/robot2'; got {namespace!r}"
        )
    return f"{namespace.rstrip('/')}/{executable}"


def security_env(keystore, enclave: str, strategy: str = "Enforce") -> dict[str, str]:
    """The environment one child needs to join the secured graph as `enclave`.

    Checks what rcl and the rmw would otherwise report late and vaguely: the keystore has an
    `enclaves/` folder, the enclave is there, and it holds every file of ENCLAVE_FILES."""
    if strategy not in STRATEGIES:
        raise SecurityError(
            f"ROS_SECURITY_STRATEGY: expected one of {list(STRATEGIES)}; got {strategy!r}"
        )
    root = Path(keystore).expanduser().resolve()
    enclaves = root / "enclaves"
    if not enclaves.is_dir():
        raise SecurityError(
            f"ROS_SECURITY_KEYSTORE: expected a keystore with an enclaves/ "
            f"folder (launch_scripts/make_keystore.py {root}); got {root}"
        )
    if not enclave.startswith("/"):
        raise SecurityError(
            f"ROS_SECURITY_ENCLAVE_OVERRIDE: expected an absolute enclave "
            f"such as /sim; got {enclave!r}"
        )
    folder = enclaves / enclave.lstrip("/")
    missing = [name for name in ENCLAVE_FILES if not (folder / name).is_file()]
    if missing:
        known = sorted(
            f"/{p.parent.relative_to(enclaves).as_posix()}" for p in enclaves.glob("**/key.pem")
        )
        raise SecurityError(
            f"ROS_SECURITY_ENCLAVE_OVERRIDE: enclave {enclave} in {root} "
            f"lacks {missing}; enclaves there: {known}"
        )
    return {
        "ROS_SECURITY_ENABLE": "true",
        "ROS_SECURITY_STRATEGY": strategy,
        "ROS_SECURITY_KEYSTORE": str(root),
        "ROS_SECURITY_ENCLAVE_OVERRIDE": enclave,
    }


def secure_graph_env(keystore, executables, namespace: str = "/", strategy: str = "Enforce"):
    """`{executable: env}` for a whole graph (what `session --secure KEYSTORE` passes on).

    Refuses at once where the middleware cannot secure anything (require_security), then
    checks every node's enclave, so that no node starts in a graph that cannot work."""
    require_security()
    return {
        exe: security_env(keystore, enclave_for(exe, namespace), strategy) for exe in executables
    }


def fastdds_library() -> Path | None:
    """The Fast DDS library the rmw loads: the environment's lib/ first, then LD_LIBRARY_PATH."""
    dirs = [
        Path(sys.prefix) / "lib",
        *(Path(p) for p in os.environ.get("LD_LIBRARY_PATH", "").split(":") if p),
    ]
    for folder in dirs:
        for name in FASTDDS_LIBS:
            if (folder / name).exists():
                return (folder / name).resolve()
    return None


def fastdds_has_security(library=None) -> bool:
    """Whether `library` (default: fastdds_library()) holds the DDS-Security builtin plugins."""
    path = Path(library) if library else fastdds_library()
    if path is None:
        raise SecurityUnavailable(
            f"no Fast DDS library ({' or '.join(FASTDDS_LIBS)}) in "
            f"{sys.prefix}/lib or LD_LIBRARY_PATH"
        )
    data = path.read_bytes()
    return all(marker in data for marker in PLUGIN_MARKERS)


def require_security(library=None) -> None:
    """Raise SecurityUnavailable, with the rmw's own words and the way out, where it cannot work."""
    path = library or fastdds_library()
    if not fastdds_has_security(path):
        raise SecurityUnavailable(
            f"--secure: {path} has no DDS-Security plugins, so every secured node would fail "
            f"with: {NO_SECURITY!r}. Use a ROS 2 whose Fast DDS is built with -DSECURITY=ON "
            f"(the apt packages or a source build); see docs/security.md"
        )
