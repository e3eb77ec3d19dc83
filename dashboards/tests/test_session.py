"""The dashboard logs in and uses TLS from the environment the Rust services read (run by
tests/tests/dashboard.rs with the other unit tests)."""

import json
import os
import tempfile
import unittest

from openvln_dashboard.bus import session_config


class SessionConfigTest(unittest.TestCase):
    def test_login_and_tls_come_from_the_environment(self):
        with tempfile.TemporaryDirectory() as d:
            pw = os.path.join(d, "dashboard.password")
            with open(pw, "w", encoding="utf-8") as f:
                f.write("from-file\n")
            env = {"OPENVLN_BUS__USER": "dashboard", "OPENVLN_BUS__PASSWORD_FILE": pw,
                   "OPENVLN_BUS__TLS__ROOT_CA": "/etc/ca.pem", "OPENVLN_BUS__TLS__MUTUAL": "true"}
            c = session_config(["tls/10.0.0.1:7447"], env)
            self.assertEqual(json.loads(c.get_json("transport/auth/usrpwd/user")), "dashboard")
            self.assertEqual(json.loads(c.get_json("transport/link/tls/root_ca_certificate")),
                             "/etc/ca.pem")
            self.assertTrue(json.loads(c.get_json("transport/link/tls/enable_mtls")))
            env["OPENVLN_BUS_PASSWORD"] = "from-env"
            self.assertEqual(
                json.loads(session_config([], env).get_json("transport/auth/usrpwd/user")),
                "dashboard")

    def test_a_user_without_a_password_is_refused(self):
        with self.assertRaises(SystemExit):
            session_config([], {"OPENVLN_BUS__USER": "dashboard"})

    def test_no_login_by_default(self):
        c = session_config(["tcp/127.0.0.1:7447"], {})
        self.assertEqual(json.loads(c.get_json("transport/auth/usrpwd/user")), None)


if __name__ == "__main__":
    unittest.main()
