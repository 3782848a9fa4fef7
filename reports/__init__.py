"""The HTML design report's Jinja2 templates and style sheet (``psidesign.reports``)."""
