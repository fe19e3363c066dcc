"""The block-streaming engine every stage runs on: read a recording in blocks, run the stage
on each, write blocks as they come.

- :mod:`.source`: a recording opened for streaming (an indexed MCAP file chunk by chunk, or a
  recording read whole where the medium has no index: stdin, a bag, a file that needs repair);
- :mod:`.read_ahead`: blocks made on another thread while the stage works;
- :mod:`.spill`: blocks kept on disk for a stage's second pass (the smoother's backward pass).
"""
