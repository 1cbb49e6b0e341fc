"""The replay file format: one self-contained HTML document holding the meshcat viewer bundle
and the recorded scene commands, each zlib-compressed and base64-encoded inside
`<script type="application/octet-stream">` tags, plus a few lines of JavaScript that inflate
them with the browser's `DecompressionStream` and feed the commands to `MeshCat.Viewer` (no
network access, no external script). `read_replay` / `replay_summary` parse a file back.
"""

from __future__ import annotations

import base64
import html
import json
import re
import zlib
from functools import lru_cache
from pathlib import Path

import numpy as np

from adaptive_tracking.viz import scene

REPLAY_FORMAT = "adaptive_tracking.replay/1"

# --------------------------------------------------------------------------- HTML


@lru_cache(maxsize=1)
def _viewer_bundle_b64() -> str:
    meshcat = scene.import_meshcat()

    bundle = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    return base64.b64encode(zlib.compress(bundle.read_bytes(), 9)).decode("ascii")


def _pack_commands(commands: list[bytes]) -> str:
    blob = b"".join(len(c).to_bytes(4, "little") + c for c in commands)
    # level 6, not 9: on a paper replay's scene 0.02 s instead of 0.11 s, for 0.15 % more bytes
    return base64.b64encode(zlib.compress(blob, 6)).decode("ascii")


_LOADER_JS = r"""
(async function () {
  const status = document.getElementById("replay-status");
  function payload(id) {
    const text = atob(document.getElementById(id).textContent.trim());
    const bytes = new Uint8Array(text.length);
    for (let i = 0; i < text.length; i++) bytes[i] = text.charCodeAt(i);
    return bytes;
  }
  async function inflate(bytes) {
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Uint8Array(await new Response(stream).arrayBuffer());
  }
  try {
    if (typeof DecompressionStream === "undefined") {
      throw new Error("this browser lacks DecompressionStream (Chrome 80+, Firefox 113+, Safari 16.4+)");
    }
    const source = new TextDecoder().decode(await inflate(payload("meshcat-viewer")));
    const script = document.createElement("script");
    script.textContent = source;
    document.head.appendChild(script);
    window.viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
    const commands = await inflate(payload("replay-scene"));
    const view = new DataView(commands.buffer, commands.byteOffset, commands.byteLength);
    let offset = 0, count = 0;
    while (offset < commands.length) {
      const size = view.getUint32(offset, true);
      offset += 4;
      window.viewer.handle_command_bytearray(commands.slice(offset, offset + size));
      offset += size;
      count += 1;
    }
    window.replayCommandCount = count;
    window.replayReady = true;
    status.remove();
  } catch (error) {
    window.replayError = String(error);
    status.textContent = "The replay could not be shown: " + error.message;
    throw error;
  }
})();
"""


def _legend(meta: dict) -> str:
    rows = []
    for run in meta["runs"]:
        rows.append(
            f'<div><span class="swatch" style="background:{run["color"]}"></span>'
            f'{html.escape(run["label"])} <span class="dim">({html.escape(run["robot"])}, '
            f'{run["duration"]:.1f} s)</span></div>'
        )
    return (
        f'<div id="legend"><b>{html.escape(meta["title"])}</b>{"".join(rows)}'
        f'<div class="dim"><span class="swatch" style="background:#{scene.DESIRED_COLOR:06x}">'
        "</span>desired path and point; coloured line: traced path</div>"
        '<div class="dim">drag: orbit, scroll: zoom; Open Controls &rarr; Animations: pause, '
        "scrub, speed</div></div>"
    )


def render_html(meta: dict, commands: list[bytes]) -> str:
    meta_json = json.dumps(meta).replace("</", "<\\/")
    return f"""<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{html.escape(meta["title"])} - adaptive_tracking replay</title>
<style>
body {{ margin: 0; overflow: hidden; font: 13px sans-serif;
  background: linear-gradient(#f7f8fb, #c3cede); }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#legend {{ position: absolute; left: 8px; top: 8px; background: rgba(255,255,255,0.85);
  padding: 6px 10px; border-radius: 4px; line-height: 1.5; max-width: 45vw; }}
#legend .swatch {{ display: inline-block; width: 12px; height: 12px; margin-right: 6px;
  vertical-align: -1px; border-radius: 2px; }}
#legend .dim {{ color: #555; }}
#replay-status {{ position: absolute; left: 8px; bottom: 8px; color: #a00; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{_legend(meta)}
<div id="replay-status">loading the replay&hellip;</div>
<script id="replay-meta" type="application/json">{meta_json}</script>
<script id="meshcat-viewer" type="application/octet-stream" data-encoding="zlib+base64">
{_viewer_bundle_b64()}
</script>
<script id="replay-scene" type="application/octet-stream" data-encoding="zlib+base64"
 data-layout="u32le length + msgpack command, repeated" data-commands="{len(commands)}">
{_pack_commands(commands)}
</script>
<script>{_LOADER_JS}</script>
</body>
</html>
"""


# --------------------------------------------------------------------------- reading


def _script_payload(document: str, element_id: str) -> str:
    match = re.search(rf'<script id="{element_id}"[^>]*>(.*?)</script>', document, re.S)
    if match is None:
        raise ValueError(f"not an adaptive_tracking replay: no <script id={element_id!r}>")
    return match.group(1).strip()


def read_replay(path) -> tuple[dict, list[dict]]:
    """(meta, commands) of a replay file: meta is the JSON the writer stored, commands the
    decoded meshcat commands in order (typed arrays as numpy arrays)."""
    import umsgpack

    document = Path(path).read_text(encoding="utf-8")
    meta = json.loads(_script_payload(document, "replay-meta"))
    blob = zlib.decompress(base64.b64decode(_script_payload(document, "replay-scene")))
    handlers = {
        0x12: lambda ext: np.frombuffer(ext.data, dtype=np.uint8),
        0x13: lambda ext: np.frombuffer(ext.data, dtype=np.int16),
        0x14: lambda ext: np.frombuffer(ext.data, dtype=np.uint16),
        0x15: lambda ext: np.frombuffer(ext.data, dtype=np.int32),
        0x16: lambda ext: np.frombuffer(ext.data, dtype=np.uint32),
        0x17: lambda ext: np.frombuffer(ext.data, dtype=np.float32),
    }
    commands, offset = [], 0
    while offset < len(blob):
        size = int.from_bytes(blob[offset:offset + 4], "little")
        offset += 4
        commands.append(umsgpack.unpackb(blob[offset:offset + size], ext_handlers=handlers))
        offset += size
    return meta, commands


def replay_summary(path) -> dict:
    """What a replay contains: duration (s) and fps of its animation, the animated clips (one
    per moving body and one per desired-point marker) with their track and keyframe counts,
    the objects by type, the line paths, the file size and any external URL it references."""
    path = Path(path)
    meta, commands = read_replay(path)
    document = path.read_text(encoding="utf-8")
    objects: dict[str, str] = {}
    clips: dict[str, dict] = {}
    duration = 0.0
    fps = None
    for command in commands:
        if command["type"] == "set_object":
            objects[command["path"]] = command["object"]["object"]["type"]
        elif command["type"] == "set_animation":
            for animation in command["animations"]:
                clip = animation["clip"]
                fps = clip["fps"]
                keyframes = [len(track["times"]) for track in clip["tracks"]]
                end = max(float(np.max(track["times"])) for track in clip["tracks"]) / clip["fps"]
                duration = max(duration, end)
                clips[animation["path"]] = {
                    "tracks": [track["name"] for track in clip["tracks"]],
                    "keyframes": max(keyframes), "duration": end,
                }
    # Plain-text parts of the document (the compressed payloads are base64, no URLs in them).
    external = re.findall(r"<(?:script|link|img|iframe|object|embed)\b[^>]*\b(?:src|href)\s*=[^>]*>",
                          document, re.I)
    urls = re.findall(r"https?://[^\s\"'<>]+", document)
    return {
        "meta": meta,
        "duration": duration,
        "fps": fps,
        "clips": clips,
        "tracks": sum(len(c["tracks"]) for c in clips.values()),
        "objects": objects,
        "lines": sorted(p for p, kind in objects.items() if kind == "Line"),
        "size_bytes": path.stat().st_size,
        "external_references": external,
        "urls": urls,
        "commands": len(commands),
    }
