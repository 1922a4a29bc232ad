"""The rig's commands, one module each; ``rig.cli`` parses and dispatches to ``run(args)``."""
