"""zenoh's own example subscriber (eclipse-zenoh/zenoh-python `examples/z_sub.py`, 1.x API), as a
user would run it against a zenswarm run, printing each sample's encoding: no zenswarm import.

    python tests/stock_z_sub.py -e tcp/127.0.0.1:7447 -k 'zenswarm/v1/**'
"""

import argparse
import json
import time

import zenoh


def main(conf: zenoh.Config, key: str) -> None:
    zenoh.init_log_from_env_or("error")
    print("Opening session...", flush=True)
    with zenoh.open(conf) as session:
        print(f"Declaring Subscriber on '{key}'...", flush=True)

        def listener(sample: zenoh.Sample) -> None:
            print(
                f">> [Subscriber] Received {sample.kind} ('{sample.key_expr}': "
                f"encoding '{sample.encoding}', {len(sample.payload)} bytes)",
                flush=True,
            )

        session.declare_subscriber(key, listener)
        print("Press CTRL-C to quit...", flush=True)
        while True:
            time.sleep(1)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="z_sub", description="zenoh sub example")
    parser.add_argument("--mode", "-m", choices=["peer", "client"], default="client")
    parser.add_argument("--connect", "-e", action="append", metavar="ENDPOINT")
    parser.add_argument("--key", "-k", default="demo/example/**")
    args = parser.parse_args()
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(args.mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if args.connect:
        conf.insert_json5("connect/endpoints", json.dumps(args.connect))
    main(conf, args.key)
