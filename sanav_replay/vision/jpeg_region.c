/* Decode a rectangle of a JPEG to 8-bit gray with the system's libjpeg-turbo (its libjpeg API).
 *
 * Built by `python -m sanav_replay.vision.jpeg` (make does it) into a shared library that
 * sanav_replay/vision/jpeg.py loads with ctypes. Rows above the rectangle are skipped
 * (jpeg_skip_scanlines: entropy-decoded, not transformed), rows below it are never read
 * (jpeg_abort_decompress), and only the iMCU columns holding it are transformed
 * (jpeg_crop_scanline). The gray output of a YCbCr or gray JPEG is its Y component, block by
 * block, so a rectangle's pixels are the same bits as those of a whole-image decode.
 *
 * Errors never exit the process: libjpeg's error_exit jumps back here and the call returns -1
 * (the caller then leaves the frame to OpenCV). Warnings (corrupt data libjpeg recovers from) are
 * counted, not printed.
 */
#include <setjmp.h>
#include <stdio.h> /* jpeglib.h needs FILE */
#include <string.h>

#include <jpeglib.h>

#define SJ_API __attribute__((visibility("default")))

struct sj_error {
    struct jpeg_error_mgr pub;
    jmp_buf jump;
};

static void sj_error_exit(j_common_ptr cinfo) { longjmp(((struct sj_error *)cinfo->err)->jump, 1); }

static void sj_output_message(j_common_ptr cinfo) { (void)cinfo; }

/* Errors jump back to the caller's setjmp (which must follow this, in the caller itself). */
static void sj_init(struct jpeg_decompress_struct *cinfo, struct sj_error *err) {
    memset(cinfo, 0, sizeof *cinfo);
    cinfo->err = jpeg_std_error(&err->pub);
    err->pub.error_exit = sj_error_exit;
    err->pub.output_message = sj_output_message;
}

static void sj_open(struct jpeg_decompress_struct *cinfo, const unsigned char *data, unsigned long size) {
    jpeg_create_decompress(cinfo);
    jpeg_mem_src(cinfo, data, size);
}

/* Header facts in info: width, height, and whether a rectangle may be decoded on its own
 * (8-bit sequential Huffman, gray or YCbCr, no Adobe/EXIF marker that a whole-image decoder
 * might act on). Returns 0, or -1 when libjpeg cannot read the header. */
SJ_API int sj_header(const unsigned char *data, unsigned long size, int *info) {
    struct jpeg_decompress_struct cinfo;
    struct sj_error err;
    sj_init(&cinfo, &err);
    if (setjmp(err.jump)) {
        jpeg_destroy_decompress(&cinfo);
        return -1;
    }
    sj_open(&cinfo, data, size);
    jpeg_save_markers(&cinfo, JPEG_APP0 + 1, 0xFFFF);  /* EXIF (orientation) */
    jpeg_save_markers(&cinfo, JPEG_APP0 + 14, 0xFFFF); /* Adobe (colour transform) */
    jpeg_read_header(&cinfo, TRUE);
    int plain = cinfo.data_precision == 8 && !cinfo.progressive_mode && !cinfo.arith_code
                && ((cinfo.num_components == 1 && cinfo.jpeg_color_space == JCS_GRAYSCALE)
                    || (cinfo.num_components == 3 && cinfo.jpeg_color_space == JCS_YCbCr))
                && cinfo.marker_list == NULL;
    info[0] = (int)cinfo.image_width;
    info[1] = (int)cinfo.image_height;
    info[2] = plain;
    jpeg_destroy_decompress(&cinfo);
    return 0;
}

/* Decode rows [y0, y1) of the columns [x0, x1) into out (height x stride bytes, the image's
 * own coordinates). The columns actually written, a superset widened to iMCU boundaries, are
 * returned in cols[0] (first) and cols[1] (end). Returns libjpeg's warning count (>= 0), or -1
 * (a libjpeg error, or a rectangle outside the image). */
SJ_API int sj_decode(const unsigned char *data, unsigned long size, unsigned char *out, int stride,
                     int x0, int y0, int x1, int y1, int *cols) {
    struct jpeg_decompress_struct cinfo;
    struct sj_error err;
    sj_init(&cinfo, &err);
    if (setjmp(err.jump)) {
        jpeg_destroy_decompress(&cinfo);
        return -1;
    }
    sj_open(&cinfo, data, size);
    jpeg_read_header(&cinfo, TRUE);
    cinfo.out_color_space = JCS_GRAYSCALE;
    jpeg_start_decompress(&cinfo);
    int width = (int)cinfo.output_width, height = (int)cinfo.output_height;
    if (x0 < 0 || y0 < 0 || x1 > width || y1 > height || x0 >= x1 || y0 >= y1 || stride < width) {
        jpeg_destroy_decompress(&cinfo);
        return -1;
    }
    JDIMENSION xoffset = (JDIMENSION)x0, cropped = (JDIMENSION)(x1 - x0);
    if (x0 > 0 || x1 < width)
        jpeg_crop_scanline(&cinfo, &xoffset, &cropped);
    cols[0] = (int)xoffset;
    cols[1] = (int)(xoffset + cropped);
    if (y0 > 0)
        jpeg_skip_scanlines(&cinfo, (JDIMENSION)y0);
    while ((int)cinfo.output_scanline < y1) {
        JSAMPROW row = out + (size_t)cinfo.output_scanline * (size_t)stride + xoffset;
        jpeg_read_scanlines(&cinfo, &row, 1);
    }
    int warnings = (int)err.pub.num_warnings;
    if ((int)cinfo.output_scanline == height)
        jpeg_finish_decompress(&cinfo);
    else
        jpeg_abort_decompress(&cinfo);
    jpeg_destroy_decompress(&cinfo);
    return warnings;
}
