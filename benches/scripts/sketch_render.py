"""Drives headless Chromium (Debian's chromium + chromium-driver) over WebDriver to time the
sketch page: load, and drawing all panels over a day, a week and everything.
Usage: sketch_render.py URL PROFILE_DIR"""
import json, socket, subprocess, sys, time, urllib.request

url, profile = sys.argv[1], sys.argv[2]
with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
driver = subprocess.Popen(["chromedriver", f"--port={port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
base = f"http://127.0.0.1:{port}"


def call(method, path, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(base + path, data=data, method=method, headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req) as r:
        return json.load(r)["value"]


try:
    for _ in range(100):
        try:
            call("GET", "/status")
            break
        except OSError:
            time.sleep(0.1)
    args = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-dev-shm-usage", "--window-size=1400,1000", f"--user-data-dir={profile}"]
    caps = {"capabilities": {"alwaysMatch": {"browserName": "chrome", "goog:chromeOptions": {"binary": "/usr/bin/chromium", "args": args}}}}
    sid = call("POST", "/session", caps)["sessionId"]
    s = f"/session/{sid}"
    js = lambda script, *a: call("POST", s + "/execute/sync", {"script": script, "args": list(a)})
    call("POST", s + "/url", {"url": url})
    while js("return document.body.dataset.ready === '1'") is not True:
        time.sleep(0.05)
    n = js("return sketch.state.n")
    end = js("return sketch.state.data.minute[sketch.state.n - 1] + 3")
    print(f"samples {n}: page load (fetch + parse + first layout) {js('return sketch.loadMs()'):.0f} ms")
    for name, span in [("day", 1440), ("week", 7 * 1440), ("all", end)]:
        ms = js("return sketch.timeDraw(arguments[0], arguments[1], 20)", 0, span)
        print(f"draw all panels, {name:4s} view: {ms:.2f} ms per frame")
    call("DELETE", s)
finally:
    driver.kill()
