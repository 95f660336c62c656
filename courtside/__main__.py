from .blender_session import leave
from .cli import main

raise SystemExit(leave(main()))
