import time, sys
import ray._raylet as r
for addr in sys.argv[1:]:
    t = time.time()
    try:
        c = r.InnerGcsClient.standalone(addr, None, 5000)
        print(addr, "ok", c.cluster_id)
    except Exception as e:
        print(addr, "raised", type(e).__name__, str(e)[:200])
    print(" took %.2f" % (time.time() - t), flush=True)
