// Same-run baseline for benchmarks/bench_protocol.py: node-ar-drone 0.3.3's own
// parseNavdata and PaVEParser on the real captures. Prints one JSON object:
// {"navdata_full": packets/s, "navdata_demo": packets/s, "pave_whole": MB/s, "pave_1460": MB/s}
// (medians over the repeats). Usage: node bench.js FIXTURES_DIR [repeats] [min_time_s] [wall|cpu]
// "cpu" times the process's CPU seconds (all threads: V8's GC and compiler helpers count).
'use strict';
const fs = require('fs');
const path = require('path');
const parseNavdata = require('ar-drone/lib/navdata/parseNavdata');
const PaVEParser = require('ar-drone/lib/video/PaVEParser');

const dir = process.argv[2];
const repeats = Number(process.argv[3] || 7);
const minTimeS = Number(process.argv[4] || 0.2);
const cpuClock = process.argv[5] === 'cpu';

function now() {
  if (cpuClock) {
    const u = process.cpuUsage();
    return (u.user + u.system) / 1e6;
  }
  return Number(process.hrtime.bigint()) / 1e9;
}

// The same method as rate() in bench_protocol.py: calibrate the calls per repeat to fill
// minTimeS, then the median over the repeats of work units per second.
function rate(work) {
  let calls = 1;
  let elapsed;
  for (;;) {
    const start = now();
    for (let i = 0; i < calls; i++) work();
    elapsed = now() - start;
    if (elapsed >= minTimeS / 4) break;
    calls *= 4;
  }
  calls = Math.max(1, Math.floor((calls * minTimeS) / elapsed));
  const rates = [];
  for (let r = 0; r < repeats; r++) {
    let units = 0;
    const start = now();
    for (let i = 0; i < calls; i++) units += work();
    rates.push(units / (now() - start));
  }
  rates.sort((a, b) => a - b);
  const m = rates.length >> 1;
  return rates.length % 2 ? rates[m] : (rates[m - 1] + rates[m]) / 2;
}

// A demo-only packet from the capture's own bytes, as bench_protocol.demo_only_packet.
function demoOnly(full) {
  const size = full.readUInt16LE(18);
  const body = full.subarray(0, 16 + size);
  let sum = 0;
  for (const b of body) sum += b;
  const tail = Buffer.alloc(8);
  tail.writeUInt16LE(0xffff, 0);
  tail.writeUInt16LE(8, 2);
  tail.writeUInt32LE(sum >>> 0, 4);
  return Buffer.concat([body, tail]);
}

const navdata = fs.readFileSync(path.join(dir, 'navdata.bin'));
const demo = demoOnly(navdata);
const pave = fs.readFileSync(path.join(dir, 'pave.bin'));
// Sink: keeps results alive so the JIT cannot drop the work.
let sink = 0;

function navRate(packet) {
  if (!parseNavdata(packet).demo) throw new Error('no demo block parsed');
  return rate(() => {
    sink += parseNavdata(packet).sequenceNumber & 1;
    return 1;
  });
}

function paveRate(chunk) {
  const pieces = [];
  for (let i = 0; i < pave.length; i += chunk) pieces.push(pave.subarray(i, i + chunk));
  return (
    rate(() => {
      const parser = new PaVEParser();
      let n = 0;
      parser.on('data', (frame) => {
        n++;
        sink += frame.payload.length & 1;
      });
      for (const p of pieces) parser.write(p);
      if (n !== 20) throw new Error('expected 20 frames, got ' + n);
      return pave.length;
    }) / 1e6
  );
}

const out = {
  navdata_full: navRate(navdata),
  navdata_demo: navRate(demo),
  pave_whole: paveRate(pave.length),
  pave_1460: paveRate(1460),
  node: process.version,
  sink: sink & 1,
};
console.log(JSON.stringify(out));
