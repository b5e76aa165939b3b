"""Write a new shared key for the camera pose datagrams (host).

    python -m pi.keygen /etc/holonomic-loc.key

64 hex characters (256 random bits) from os.urandom, file mode 0600; copy the same file to the
vision laptop (vision_server run --key-file) and name it in [supervisor] hmac_key_file.
"""

import argparse
import os
import secrets
import sys


def keygen(path, force=False):
    """Create path holding a new key; FileExistsError unless force."""
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    fd = os.open(path, flags, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(32) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m pi.keygen",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("path", help="key file to create")
    ap.add_argument("--force", action="store_true", help="overwrite an existing file")
    args = ap.parse_args(argv)
    try:
        keygen(args.path, args.force)
    except FileExistsError:
        print("keygen: %s exists (use --force to replace it)" % args.path, file=sys.stderr)
        return 2
    except OSError as e:
        print("keygen: %s: %s" % (args.path, e.strerror), file=sys.stderr)
        return 2
    print("keygen: wrote %s (mode 0600)" % args.path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
