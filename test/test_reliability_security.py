"""SROS2 with the PyPI wheels: enforced security fails closed, and says why.

The Jazzy wheels' Fast DDS is built without its security plugins (-DSECURITY=OFF), so rclpy
cannot run a secured node; with ROS_SECURITY_STRATEGY=Enforce a node must then refuse to start
rather than run open. If this test fails because the node started, the wheels gained security:
follow docs/architecture.md, "Network surface", to turn SROS2 on.
"""

import os
import subprocess
import sys
import textwrap

PROBE = textwrap.dedent("""
    import rclpy
    rclpy.init(args=['--ros-args', '--enclave', '/obb_fabric/transport_planner'])
    try:
        rclpy.create_node('secure_probe')
        print('NODE STARTED')
    except Exception as error:
        print('REFUSED', error)
""")


def test_enforced_security_fails_closed_with_the_reason(tmp_path):
    enclave = tmp_path / 'enclaves' / 'obb_fabric' / 'transport_planner'
    enclave.mkdir(parents=True)
    for name in ('identity_ca.cert.pem', 'permissions_ca.cert.pem', 'governance.p7s',
                 'permissions.p7s', 'cert.pem', 'key.pem'):
        (enclave / name).write_text('placeholder: no SROS2 keystore tool on PyPI\n')
    env = dict(os.environ, ROS_DOMAIN_ID='129', ROS_SECURITY_ENABLE='true',
               ROS_SECURITY_STRATEGY='Enforce', ROS_SECURITY_KEYSTORE=str(tmp_path),
               RMW_IMPLEMENTATION='rmw_fastrtps_cpp')
    out = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True,
                         text=True, timeout=60)
    assert 'NODE STARTED' not in out.stdout
    assert "doesn't have the security libraries" in out.stdout, out.stdout + out.stderr
