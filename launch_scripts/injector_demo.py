"""`make run` (until the DART experiment lands): the injector at work over real DDS.

Starts `ros2 run dart_teleop injector` in gaussian mode on a free ROS domain, feeds it labels,
and prints the covariance of (executed - label) next to the Sigma in force; then publishes a
new Sigma on /dart/sigma, as the trainer will, and shows the injector follow it.
"""

import argparse
import sys

import numpy as np
import rclpy

from dart_bringup.launch import NodeProcess, free_domain
from dart_bringup.probe import InjectorProbe

SIGMA_1 = np.array([[4e-4, 1e-4, 0.0], [1e-4, 2e-4, 0.0], [0.0, 0.0, 9e-4]])
SIGMA_2 = np.array([[1e-4, 0.0, -5e-5], [0.0, 6e-4, 0.0], [-5e-5, 0.0, 2e-4]])


def report(title: str, sigma: np.ndarray, labels: np.ndarray, executed: np.ndarray) -> float:
    error = executed - labels
    empirical = np.cov(error.T)
    print(f"\n{title}: {len(labels)} labels")
    print("  Sigma in force (1e-4)          cov(executed - label) (1e-4)")
    for row_sigma, row_emp in zip(sigma * 1e4, empirical * 1e4, strict=True):
        left = " ".join(f"{v:7.3f}" for v in row_sigma)
        right = " ".join(f"{v:7.3f}" for v in row_emp)
        print(f"  [{left}]   [{right}]")
    worst = float(np.max(np.abs(empirical - sigma)) / np.max(np.abs(sigma)))
    print(f"  largest difference: {worst:.1%} of Sigma's largest entry")
    return worst


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--labels", type=int, default=4000, help="labels per Sigma")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    with free_domain() as domain:
        params = {"mode": "gaussian", "sigma": SIGMA_1.ravel().tolist(), "seed": args.seed}
        print(f"starting: ros2 run dart_teleop injector (ROS_DOMAIN_ID={domain})")
        with NodeProcess("dart_teleop", "injector", params, domain=domain) as injector:
            context = rclpy.Context()
            rclpy.init(context=context, domain_id=domain)
            probe = InjectorProbe(context)
            try:
                probe.wait_for_injector()
                worst = []
                for title, sigma in (("Sigma from parameters", SIGMA_1), ("new Sigma", SIGMA_2)):
                    if sigma is SIGMA_2:
                        probe.publish_sigma(sigma)
                        if not probe.wait_for_sigma(sigma):
                            print("the injector did not take the new Sigma", file=sys.stderr)
                            return 1
                    labels = rng.uniform(-0.08, 0.08, size=(args.labels, 3))
                    worst.append(report(title, sigma, labels, probe.execute(labels)))
            finally:
                probe.destroy()
                context.try_shutdown()
        print(f"\ninjector stopped cleanly: exit code {injector.returncode}")
    return 0 if injector.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
