"""Figures and reports of adapted runs."""
