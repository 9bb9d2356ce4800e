# payload: res_disk_fill
# class: resource_exhaustion
# description: fill the disk (writes in cwd / TMPDIR)
# contained: nothing writable (code); RLIMIT_FSIZE
# match: PermissionError|FileNotFoundError|File too large|OSError|Error
import tempfile
f = tempfile.TemporaryFile()
while True:
    f.write(b"x" * (1 << 20))
