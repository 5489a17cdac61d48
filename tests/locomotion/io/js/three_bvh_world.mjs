// Reads a BVH file with the vendored three.js BVHLoader and prints, as JSON, the world position of
// every joint (End Sites left out) at every `stride`-th frame, played through three's AnimationMixer
// as a web page would play it.  Usage: node three_bvh_world.mjs VENDOR_DIR FILE.bvh [STRIDE]
import { register } from 'node:module';
import { readFileSync } from 'node:fs';
import { pathToFileURL } from 'node:url';
import path from 'node:path';

const [vendorDir, bvhPath, strideText] = process.argv.slice(2);
const stride = Math.max(1, parseInt(strideText || '1', 10));
const threeUrl = pathToFileURL(path.join(vendorDir, 'three', 'build', 'three.module.js')).href;

// The vendored examples import the bare specifier 'three', which a page maps with an import map;
// this resolve hook is node's equivalent of that map.
const hook = `export async function resolve(specifier, context, next) {
  if (specifier === 'three') return { url: ${JSON.stringify(threeUrl)}, shortCircuit: true };
  return next(specifier, context);
}`;
register('data:text/javascript,' + encodeURIComponent(hook), import.meta.url);

const THREE = await import('three');
const { BVHLoader } = await import(
  pathToFileURL(path.join(vendorDir, 'three', 'examples', 'jsm', 'loaders', 'BVHLoader.js')).href);

const text = readFileSync(bvhPath, 'utf8');
const frameTime = parseFloat(text.match(/Frame Time:\s*(\S+)/)[1]);
const frames = parseInt(text.match(/Frames:\s*(\d+)/)[1], 10);
const { skeleton, clip } = new BVHLoader().parse(text);
const bones = skeleton.bones.filter((bone) => bone.name !== 'ENDSITE');
const root = skeleton.bones[0];
const mixer = new THREE.AnimationMixer(root);
const action = mixer.clipAction(clip);
action.setLoop(THREE.LoopOnce, 1);
action.clampWhenFinished = true;
action.play();
const world = new THREE.Vector3();
const positions = [];
const sampled = [];
for (let frame = 0; frame < frames; frame += stride) {
  mixer.setTime(frame * frameTime);
  root.updateMatrixWorld(true);
  positions.push(bones.map((bone) => bone.getWorldPosition(world).toArray()));
  sampled.push(frame);
}
process.stdout.write(JSON.stringify({ names: bones.map((bone) => bone.name), frames: sampled, positions }));
