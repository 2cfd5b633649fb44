"""What every command runs on: lazy imports, signals, worker processes, the C allocator's memory.

Standard library only (numpy and the readers are imported by the stages
that need them), so that the command line can set these up before it loads
anything heavy.
"""
