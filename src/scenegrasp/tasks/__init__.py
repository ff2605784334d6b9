"""The Hydra entry points of the `scenegrasp` commands: each reads its config and calls the library."""
