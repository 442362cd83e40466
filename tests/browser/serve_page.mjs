// The page of `hoigpt serve` in headless Chromium through Playwright (playwright-core with
// Debian's /usr/bin/chromium): browse, open a sequence and see the hands drawn, scrub, generate
// from a sentence, and the error messages. Usage: node serve_page.mjs URL SCREENSHOT_DIR
// (HOIGPT_PLAYWRIGHT: the playwright-core folder). Exits 1 with the failed checks.
import path from 'node:path';
import fs from 'node:fs';

const [url, shots] = process.argv.slice(2);
const { chromium } = await import(path.join(process.env.HOIGPT_PLAYWRIGHT, 'index.mjs'));
fs.mkdirSync(shots, { recursive: true });
const failures = [];
const check = (ok, what) => { if (!ok) failures.push(what); console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`); };

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-gpu', '--enable-unsafe-swiftshader', '--use-angle=swiftshader', '--disable-quic',
         '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync'],
});
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 800 } });
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  await page.goto(url);
  await page.waitForSelector('.seq', { timeout: 30000 });
  check((await page.$$('#dataset option')).length >= 1, 'a dataset is listed');
  check((await page.$$('.seq')).length >= 1, 'its sequences are listed');

  // Open the first sequence: the canvas shows the hands (saturated blue and orange pixels).
  await page.click('.seq');
  await page.waitForSelector('.view canvas', { timeout: 30000 });
  await page.waitForFunction(() => window.hoigpt.state.frames > 1, null, { timeout: 30000 });
  await page.waitForTimeout(1500);
  const coloured = async () => page.$eval('.view canvas', (c) => {
    const tmp = document.createElement('canvas');
    tmp.width = c.width;
    tmp.height = c.height;
    const g = tmp.getContext('2d');
    g.drawImage(c, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4) if (Math.abs(d[i] - d[i + 1]) + Math.abs(d[i + 1] - d[i + 2]) > 60) ++n;
    return n;
  });
  const drawn = await coloured();
  check(drawn > 500, `the opened sequence draws hand pixels (${drawn})`);
  await page.screenshot({ path: path.join(shots, 'sequence.png') });

  // The scrubber moves the frame.
  await page.$eval('#timeline', (el) => { el.value = '5'; el.dispatchEvent(new Event('input')); });
  check((await page.textContent('#frame')).startsWith('frame 5 '), 'the scrubber sets frame 5');
  check((await page.textContent('#play')) === 'Play', 'scrubbing pauses');

  // Generation from a sentence returns and plays.
  await page.fill('#text', 'The right hand lifts the box.');
  await page.fill('#seconds', '2');
  await page.click('#go');
  await page.waitForFunction(() => /sequence\(s\) in|unavailable|error/i.test(document.getElementById('genstatus').textContent),
                             null, { timeout: 180000 });
  const gen = await page.textContent('#genstatus');
  check(/1 sequence\(s\) in/.test(gen), `generation returns (${gen})`);
  await page.waitForFunction(() => window.hoigpt.state.frames > 1, null, { timeout: 30000 });
  await page.click('#play');  // play again
  const f0 = await page.textContent('#frame');
  await page.waitForTimeout(1200);
  check((await page.textContent('#frame')) !== f0, 'the generated sequence plays');
  check((await page.textContent('.view .label')).startsWith('sample 1'), 'the generated sample is in the view');
  await page.screenshot({ path: path.join(shots, 'generated.png') });

  // Errors show their messages.
  await page.fill('#text', '   ');
  await page.click('#go');
  await page.waitForFunction(() => document.getElementById('genstatus').className === 'error', null, { timeout: 30000 });
  check(/empty/.test(await page.textContent('#genstatus')), 'an empty sentence is refused with a message');
  await page.goto('about:blank');
  await page.goto(`${url}/#open=nope/x`);
  await page.waitForFunction(() => document.getElementById('status').textContent.length > 0, null, { timeout: 30000 });
  check(/no dataset 'nope'/.test(await page.textContent('#status')), 'an unknown dataset shows its message');
  await page.screenshot({ path: path.join(shots, 'error.png') });
  check(errors.length === 0, `no script errors (${errors.join('; ')})`);
} finally {
  await browser.close();
}
if (failures.length) {
  console.log(`${failures.length} browser check(s) failed`);
  process.exit(1);
}
console.log('all browser checks passed');
