// node side of benchmarks/bench_instructions.py: N passes of one workload after a
// warm-up (the JIT's tiers), for callgrind to count.
// Usage: node instructions.js FIXTURES_DIR nav_all|whole|seg N
'use strict';
const fs = require('fs');
const path = require('path');
const parseNavdata = require('ar-drone/lib/navdata/parseNavdata');
const PaVEParser = require('ar-drone/lib/video/PaVEParser');

const [dir, what, n] = [process.argv[2], process.argv[3], Number(process.argv[4])];
const navdata = fs.readFileSync(path.join(dir, 'navdata.bin'));
const pave = fs.readFileSync(path.join(dir, 'pave.bin'));
let sink = 0;

function framing(chunk) {
  const pieces = [];
  for (let i = 0; i < pave.length; i += chunk) pieces.push(pave.subarray(i, i + chunk));
  return () => {
    const parser = new PaVEParser();
    parser.on('data', (frame) => {
      sink += frame.payload.length & 1;
    });
    for (const p of pieces) parser.write(p);
  };
}

const work = {
  nav_all: () => {
    sink += parseNavdata(navdata).sequenceNumber & 1;
  },
  whole: framing(pave.length),
  seg: framing(1460),
}[what];
for (let i = 0; i < 200; i++) work();
for (let i = 0; i < n; i++) work();
if (sink < 0) console.log(sink);
