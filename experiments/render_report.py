"""Render a ``report.html`` of ``jaxvcs montecarlo`` to a PNG with headless Chromium, as
a person opening it in a browser would see it (no server: the page is read from disk).

    python -m experiments.render_report runs/montecarlo-.../report.html [--png out.png]

Also the helpers the suite uses to check a report (tests/test_montecarlo_report.py):
:func:`chromium` finds the browser (Debian's ``chromium`` package; ``CHROMIUM`` names
another), :func:`loaded_dom` returns the DOM after the page loaded with a small probe
script added to a copy of it, which writes into the DOM how many images decoded
(``complete`` and ``naturalWidth > 0``) and how many there are.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import tempfile

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
         "--virtual-time-budget=10000")
PROBE = ('<script>window.addEventListener("load",function(){var im=document.images,ok=0;'
         'for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)ok++;}'
         'document.body.setAttribute("data-images-loaded",ok);'
         'document.body.setAttribute("data-images-total",im.length);});</script>')


def chromium() -> str | None:
    """The headless browser's path: $CHROMIUM, else chromium / chromium-browser /
    google-chrome on PATH; None if there is none."""
    env = os.environ.get("CHROMIUM")
    if env:
        return env
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _run(args: list, timeout: float) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:   # no shared state between runs
        return subprocess.run([*args, f"--user-data-dir={profile}"], capture_output=True,
                              text=True, timeout=timeout)


def loaded_dom(html_path: str, browser: str | None = None, timeout: float = 120) -> dict:
    """{"dom": the page's DOM after load, "loaded": images decoded, "total": images}
    (the probe runs in a copy of the page beside it, removed afterwards)."""
    browser = browser or chromium()
    if browser is None:
        raise FileNotFoundError("no chromium found (install Debian's chromium package)")
    with open(html_path, encoding="utf-8") as f:
        page = f.read()
    fd, probe_path = tempfile.mkstemp(suffix=".html", dir=os.path.dirname(
        os.path.abspath(html_path)))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(page.replace("</body>", PROBE + "</body>", 1))
        r = _run([browser, *FLAGS, "--dump-dom", "file://" + os.path.abspath(probe_path)],
                 timeout)
    finally:
        os.unlink(probe_path)
    dom = r.stdout
    if r.returncode != 0 or "<body" not in dom:
        raise RuntimeError(f"chromium --dump-dom failed ({r.returncode}): "
                           f"{r.stderr.strip()[-300:]}")
    got = lambda name: int(re.search(rf'{name}="(\d+)"', dom).group(1)) \
        if re.search(rf'{name}="(\d+)"', dom) else None
    return dict(dom=dom, loaded=got("data-images-loaded"), total=got("data-images-total"))


def screenshot(html_path: str, png_path: str, width: int = 1400, height: int = 4000,
               browser: str | None = None, timeout: float = 120) -> str:
    """The page rendered to png_path (width x height px) by headless Chromium."""
    browser = browser or chromium()
    if browser is None:
        raise FileNotFoundError("no chromium found (install Debian's chromium package)")
    r = _run([browser, *FLAGS, f"--window-size={width},{height}",
              f"--screenshot={os.path.abspath(png_path)}",
              "file://" + os.path.abspath(html_path)], timeout)
    if r.returncode != 0 or not os.path.exists(png_path):
        raise RuntimeError(f"chromium --screenshot failed ({r.returncode}): "
                           f"{r.stderr.strip()[-300:]}")
    return png_path


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.render_report",
                                 description="Render a jaxvcs montecarlo report.html to a "
                                             "PNG with headless Chromium.")
    ap.add_argument("report", metavar="REPORT.html")
    ap.add_argument("--png", default=None, help="output (default: beside it, .png)")
    ap.add_argument("--width", type=int, default=1400)
    ap.add_argument("--height", type=int, default=4000)
    args = ap.parse_args(argv)
    if chromium() is None:
        ap.error("no chromium found: install Debian's chromium package (apt-get install "
                 "chromium) or set CHROMIUM to a Chrome / Chromium binary")
    out = args.png or os.path.splitext(args.report)[0] + ".png"
    state = loaded_dom(args.report)
    screenshot(args.report, out, args.width, args.height)
    print(f"wrote {out} ({state['loaded']}/{state['total']} images loaded)")


if __name__ == "__main__":
    main()
