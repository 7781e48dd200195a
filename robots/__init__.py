"""Robot models shipped as package data (mujoco_menagerie layout: one folder per robot)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent
JACKAL_DIR = ROOT / "jackal"
JACKAL_XML = JACKAL_DIR / "jackal.xml"
JACKAL_SCENE_XML = JACKAL_DIR / "scene.xml"
