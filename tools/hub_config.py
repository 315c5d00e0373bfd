"""JupyterHub configuration of a course on one machine (`python3 course.py hub`; see tools/hub.py).

Everything comes from the settings that tools/hub.py wrote (COURSE_HUB_SETTINGS). A real deployment
keeps the kit and swaps only `authenticator_class` and `spawner_class` here (README, "For instructors:
a course on a hub").
"""
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from hub_spawner import ClassListAuthenticator, CourseSpawner  # noqa: E402

c = get_config()  # noqa: F821 (provided by JupyterHub)
s = json.loads(Path(os.environ["COURSE_HUB_SETTINGS"]).read_text(encoding="utf-8"))
users = json.loads(Path(s["users_file"]).read_text(encoding="utf-8"))["users"]
state = Path(s["state"])

c.JupyterHub.ip = s["ip"]
c.JupyterHub.port = s["port"]
c.JupyterHub.hub_ip = "127.0.0.1"
c.JupyterHub.hub_port = s["hub_port"]
c.ConfigurableHTTPProxy.command = [s["chp"]]
c.ConfigurableHTTPProxy.api_url = f"http://127.0.0.1:{s['proxy_api_port']}"
c.ConfigurableHTTPProxy.pid_file = str(state / "proxy.pid")
c.JupyterHub.db_url = f"sqlite:///{state / 'jupyterhub.sqlite'}"
c.JupyterHub.cookie_secret_file = str(state / "jupyterhub_cookie_secret")
c.JupyterHub.cleanup_servers = True  # stopping the hub stops every user's server

c.JupyterHub.authenticator_class = ClassListAuthenticator
c.Authenticator.allowed_users = set(users)
c.Authenticator.admin_users = {u for u, r in users.items() if r["role"] == "instructor"}
c.JupyterHub.spawner_class = CourseSpawner
c.Spawner.default_url = "/lab"
c.Spawner.ip = "127.0.0.1"
c.Spawner.env_keep = ["LANG", "LC_ALL", "OPENBLAS_NUM_THREADS", "OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"]
c.Spawner.start_timeout = 120
c.Spawner.http_timeout = 120
