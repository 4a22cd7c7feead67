"""Tools for people: live watch, log info/plot/export/recover, replay of a recording to a ground station."""
