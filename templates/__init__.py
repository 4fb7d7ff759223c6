"""The jinja2 templates of the firmware (shipped inside the package as tpmgen._templates)."""
