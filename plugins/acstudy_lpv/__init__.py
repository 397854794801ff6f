"""acstudy_lpv plugin."""
