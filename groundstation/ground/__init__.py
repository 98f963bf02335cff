"""The ground side: what an operator's station does with the vehicles it finds.

telemetry follows one vehicle's State stream, fleet finds the vehicles and their owners, tune runs the
closed-loop auto-tune, ui is the Viser dashboard over them.
"""
