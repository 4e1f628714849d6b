"""Tailbot ground station: tracking, planning, MOCCT, fleet dispatch and the CLI."""
