"""A screenshot of the operator console during a session with noise on (docs/images/console.png).

Graph: recorder (into a temporary directory), sim (real time), injector (mode gaussian, Sigma
published on dart/sigma, latched), teleop (source console), console. In headless Chromium the
script drives episode 0 with held keys, ends it (the sim's horizon set to its step count),
starts the next one with the page's "next episode" button, and takes the screenshot while 'u'
(forward-left, at 59% speed after five z) is held, so the label and the noisy executed
command differ on the bars and on the Sigma ellipse.

    source launch_scripts/env.sh && python benchmarks/console_screenshot.py [--out PATH]
"""

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import rclpy
from console_latency import CHROMIUM, console_url, launch_browser, open_console
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from dart_bringup.launch import NodeProcess, free_domain
from dart_bringup.probe import GraphProbe
from dart_interface import names, qos
from dart_interface.messages import sigma_to_msg

ROOT = Path(__file__).resolve().parent.parent
SIGMA = [[1.0e-3, 4.0e-4, 0.0], [4.0e-4, 6.0e-4, 0.0], [0.0, 0.0, 1.0e-3]]
SIM = {"lockstep": False, "image_width": 128, "image_height": 128, "control_rate_hz": 10.0,
       "horizon": 100000}  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images" / "console.png")
    args = parser.parse_args(argv)
    if not Path(CHROMIUM).exists():
        print(f"{CHROMIUM} is absent: run launch_scripts/setup.sh", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    work = Path(tempfile.mkdtemp(prefix="console_shot-"))
    with free_domain() as domain:
        nodes = [
            NodeProcess("dart_teleop", "recorder", {"data_dir": str(work / "data"),
                                                    "session": "console_demo"},
                        domain=domain, log_dir=work),
            NodeProcess("hsr_sim", "sim", SIM, domain=domain, log_dir=work),
            NodeProcess("dart_teleop", "injector", {"mode": "gaussian", "seed": 7},
                        domain=domain, log_dir=work),
            NodeProcess("dart_teleop", "teleop", {"source": "console"}, domain=domain,
                        log_dir=work),
            NodeProcess("dart_teleop", "console", {"port": 0}, domain=domain, log_dir=work),
        ]  # fmt: skip
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        probe = GraphProbe(context, "console_shot")
        sim_params = probe.node.create_client(SetParameters, "sim/set_parameters")
        sigma_pub = probe.node.create_publisher(Float64MultiArray, names.SIGMA, qos.LATCHED_QOS)
        try:
            url = console_url(nodes[-1])
            sigma_pub.publish(sigma_to_msg(SIGMA))
            probe.wait(lambda: probe.node.count_subscribers(names.CONSOLE_CMD) > 0, 60,
                       "the teleop's console source")  # fmt: skip
            with sync_playwright() as playwright:
                browser = launch_browser(playwright, str(work / "profile"))
                page = open_console(browser, url)
                for key, seconds in (("i", 2.0), ("j", 1.0), ("i", 1.5)):
                    page.keyboard.down(key)
                    probe.spin_for(seconds)
                    page.keyboard.up(key)
                step = int(page.evaluate("document.getElementById('step').textContent"))
                horizon = Parameter("horizon", Parameter.Type.INTEGER, step + 2)
                request = SetParameters.Request(parameters=[horizon.to_parameter_msg()])
                probe.wait(sim_params.service_is_ready, 30, "the sim's parameter service")
                probe.call(sim_params, request)
                page.wait_for_function(
                    "/horizon|success/.test(document.getElementById('episode').textContent)",
                    timeout=30000,
                )
                horizon = Parameter("horizon", Parameter.Type.INTEGER, SIM["horizon"])
                probe.call(sim_params, SetParameters.Request(
                    parameters=[horizon.to_parameter_msg()]))  # fmt: skip
                page.click("button[data-key=next]")
                page.wait_for_function(
                    "document.getElementById('episode').textContent.startsWith('1 ')",
                    timeout=30000,
                )
                for _ in range(5):  # speeds down 10% each: a label inside the limit box
                    page.keyboard.press("z")
                page.keyboard.down("u")
                probe.spin_for(1.5)
                page.wait_for_function("window.consoleStats.states > 0")
                args.out.parent.mkdir(parents=True, exist_ok=True)
                page.set_viewport_size({"width": 1440, "height": 600})  # grows to the page
                page.screenshot(path=str(args.out), full_page=True)
                page.keyboard.up("u")
                browser.close()
        finally:
            probe.destroy()
            context.try_shutdown()
            codes = {n.name: n.stop() for n in reversed(nodes)}
    print(f"wrote {args.out}; node exit codes {codes}")
    if any(codes.values()):
        print(f"logs kept in {work}", file=sys.stderr)
        return 1
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
