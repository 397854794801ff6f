"""acstudy_vcc plugin."""
