"""acstudy_control plugin."""
