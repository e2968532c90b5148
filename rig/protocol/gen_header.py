"""Write the C header of the rig protocol: ``python3 gen_header.py OUT.h``.

Loads ``magcarrier/rig/link/protocol_spec.py`` by path (standard library only), so the firmware build
needs no installed package, only Python >= 3.11.
"""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location(
    "_protocol_spec", ROOT / "magcarrier" / "rig" / "link" / "protocol_spec.py"
)
mod = importlib.util.module_from_spec(_spec)
sys.modules["_protocol_spec"] = mod
_spec.loader.exec_module(mod)

out = Path(sys.argv[1])
out.parent.mkdir(parents=True, exist_ok=True)
text = mod.c_header(mod.load_spec(ROOT / "rig" / "protocol" / "protocol.toml"))
if not out.exists() or out.read_text() != text:
    out.write_text(text)
