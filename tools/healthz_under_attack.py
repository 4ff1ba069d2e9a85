"""The attacks of docs/operations.md ("Under attack") against a running
`velopace serve`, with /healthz polled every 20 ms throughout: prints each
attack's answers and the slowest /healthz answer during it.

    python3 tools/healthz_under_attack.py target/release/velopace
"""
import socket, struct, subprocess, threading, time, os, random, sys, http.client, tempfile
BIN = sys.argv[1] if len(sys.argv) > 1 else 'target/release/velopace'
PORT = 18080
db = os.path.join(tempfile.mkdtemp(prefix='velopace-attack-'), 'velopace.db')
srv = subprocess.Popen([BIN, 'serve', '--database', db, '--addr', f'127.0.0.1:{PORT}'], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
key = srv.stdout.readline().split()[-1]  # a first start prints "api key: vp_…" first
time.sleep(0.5)
lat = []; phase = ['idle']; stop = False
def poll():
    while not stop:
        t = time.time()
        try:
            s = socket.create_connection(('127.0.0.1', PORT), timeout=30)
            s.sendall(b'GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n')
            data = s.recv(4096); s.close()
            ok = b'200' in data.split(b'\r\n')[0]
        except Exception as e:
            ok = False
        lat.append((phase[0], time.time() - t, ok))
        time.sleep(0.02)
threading.Thread(target=poll, daemon=True).start()
def req(method, path, body=b'', ctype='application/json'):
    c = http.client.HTTPConnection('127.0.0.1', PORT, timeout=120)
    c.request(method, path, body=body, headers={'Authorization': f'Bearer {key}', 'Content-Type': ctype})
    r = c.getresponse(); d = r.read(); c.close(); return r.status, d
def crc(b):
    T=[0x0000,0xCC01,0xD801,0x1400,0xF001,0x3C00,0x2800,0xE401,0xA001,0x6C00,0x7800,0xB401,0x5000,0x9C01,0x8801,0x4400]
    c=0
    for x in b:
        for n in (x & 15, x >> 4):
            t=T[c&15]; c=((c>>4)&0x0FFF)^t^T[n]
    return c
def wide_fit(records=60000, extra=251):
    d = bytearray([0x40,0,0]) + struct.pack('<H',20) + bytes([3+extra]) + bytes([0,4,0x85,1,4,0x85,2,2,0x84])
    nums=[n for n in range(3,255) if n!=78][:extra]
    for n in nums: d += bytes([n,1,2])
    pad = bytes([7])*extra
    for i in range(records):
        d += b'\x00' + struct.pack('<iiH', int((45+i*9e-6)*2**31/180), int(13*2**31/180), 3000) + pad
    h = bytearray([14,0x10]) + struct.pack('<H',2132) + struct.pack('<I',len(d)) + b'.FIT'
    h += struct.pack('<H', crc(h)); f = h + d; f += struct.pack('<H', crc(f)); return bytes(f)
def run(name, fn):
    phase[0] = name; t = time.time(); out = fn(); dt = time.time() - t
    ls = [l for p, l, ok in lat if p == name]; bad = sum(1 for p, l, ok in lat if p == name and not ok)
    print(f'{name}: {dt:.1f}s, answers {out}; /healthz max {max(ls)*1000 if ls else -1:.0f} ms, p50 {sorted(ls)[len(ls)//2]*1000 if ls else -1:.0f} ms over {len(ls)} polls, failures {bad}', flush=True)
fit = wide_fit()
print('wide FIT bytes', len(fit), flush=True)
def two_fits():
    res = []
    th = [threading.Thread(target=lambda: res.append(req('POST','/v1/courses?name=wide', fit, 'application/vnd.ant.fit')[0])) for _ in range(2)]
    [t.start() for t in th]; [t.join() for t in th]; return res
run('two wide FITs at once', two_fits)
seg = b'{"course": {"segments": [' + b','.join([b'{"length_m":1,"grade":0}']*671080) + b']}, "name": "huge"}'
def huge():
    res = []
    th = [threading.Thread(target=lambda: res.append(req('POST','/v1/courses', seg)[0])) for _ in range(4)]
    [t.start() for t in th]; [t.join() for t in th]; return res
print('huge JSON course bytes', len(seg), flush=True)
run('four huge JSON courses at once', huge)
def methods():
    res = {}
    for i in range(3000):
        m = ''.join(random.choice('ABCDEFGHIJKLMNOPQRSTUVWXYZ') for _ in range(8))
        s, _ = req(m, '/v1/plans'); res[s] = res.get(s, 0) + 1
    return res
run('3000 requests with invented methods', methods)
def idle():
    socks = []
    for i in range(2000):
        try: socks.append(socket.create_connection(('127.0.0.1', PORT), timeout=5))
        except Exception: break
    time.sleep(3)
    n = len(socks); [s.close() for s in socks]; return f'{n} idle connections held 3 s'
run('2000 idle connections', idle)
def slow():
    s = socket.create_connection(('127.0.0.1', PORT)); s.sendall(b'GET /healthz HTTP/1.1\r\nHost: x\r\n')
    time.sleep(3); s.close(); return 'a half-sent header held 3 s'
run('a slow client', slow)
stop = True; time.sleep(0.1)
srv.terminate(); srv.wait(timeout=30)
