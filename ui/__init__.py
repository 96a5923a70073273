"""Dialogs and widgets; only this package and plugin.py touch iface."""
