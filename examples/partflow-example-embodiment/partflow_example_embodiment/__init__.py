"""Example third-party partflow embodiment plugin."""
