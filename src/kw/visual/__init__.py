"""Pictures for people, shared by every step that makes them: contact sheets of frames (``sheets``), H.264
videos, animated GIFs and labelled side-by-side panels (``video``)."""
