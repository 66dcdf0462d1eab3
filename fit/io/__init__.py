"""Files: the keyframe file and its schema, glTF/OBJ export, mask images, atomic writes (`docs/architecture.md`)."""
