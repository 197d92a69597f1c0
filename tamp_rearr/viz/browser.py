"""Open a replay HTML in headless Chromium and list the objects in its Meshcat scene.

For tests and checks without a display: the page is loaded with a small probe appended that,
once the recorded commands have run, writes the names of every object of the three.js scene
into the DOM, which Chromium dumps. Software WebGL (SwiftShader) stands in for a GPU.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

PROBE = """<script>
setTimeout(function () {
  var names = [];
  viewer.scene.traverse(function (o) { if (o.name) names.push(o.name); });
  var el = document.createElement('pre'); el.id = 'scene-probe'; el.textContent = names.join('\\n');
  document.body.appendChild(el);
}, 3000);
</script></body>"""


def chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def scene_names(html: Path, timeout: float = 120.0) -> list[str]:
    """Names of the objects in the Meshcat scene of a replay, as a browser builds it."""
    exe = chromium()
    if exe is None:
        raise FileNotFoundError("no chromium on PATH (Debian: apt-get install chromium)")
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / "probe.html"
        probe.write_text(Path(html).read_text().replace("</body>", PROBE, 1))
        out = subprocess.run(
            [exe, "--headless=new", "--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
             "--virtual-time-budget=20000", "--dump-dom", probe.as_uri()],
            capture_output=True, text=True, timeout=timeout)
    dom = out.stdout
    start = dom.find('id="scene-probe">')
    if start < 0:
        return []
    body = dom[start + len('id="scene-probe">'):]
    return body[:body.find("</pre>")].splitlines()
